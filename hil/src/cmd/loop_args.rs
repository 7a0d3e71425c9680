//! The options `hil run` and `hil soak` share, defined once: the loop (its link, deadline,
//! watchdog, real time and the controller build under test) and the verdict's outputs.

use std::path::PathBuf;

use anyhow::Result;
use runtime::LinkSpec;

use super::{controller_build_arg, default_deadline_us, no_brs, BuildArg};

/// The loop's options.
#[derive(Debug, clap::Args)]
pub struct LoopArgs {
    /// The link that closes the loop: `iceoryx2` (shared memory) or `can:IFACE`
    /// (SocketCAN, e.g. can:vcan0 or can:can0).
    #[arg(long, default_value = "iceoryx2", value_name = "LINK")]
    pub link: String,
    /// With `--link can:IFACE`: the CAN FD frame set instead of classic CAN.
    #[arg(long)]
    pub can_fd: bool,
    /// With `--can-fd`: send the FD frames without bit-rate switching (BRS), the data
    /// phase at the nominal bit rate, for a bus or adapter with no data bit rate set
    /// (the same as `HIL_CAN_FD_NO_BRS=1`).
    #[arg(long, requires = "can_fd")]
    pub can_fd_no_brs: bool,
    /// Command deadline after the start of each period, us [default: 500; 800 on classic
    /// CAN, whose five frames alone take up to 635 us of bus time at 1 Mbit/s].
    #[arg(long, value_name = "US")]
    pub deadline_us: Option<u64>,
    /// Consecutive deadline misses after which the plant goes to its safe state (default:
    /// 20 ms worth).
    #[arg(long, default_value_t = 20, value_name = "N")]
    pub safe_after_misses: u64,
    /// Do not ask for SCHED_FIFO, CPU pinning, mlockall or cpu_dma_latency.
    #[arg(long)]
    pub no_rt: bool,
    /// The controller under test is this build: a shared library implementing
    /// include/hil_controller.h, loaded into the controller process in place of the
    /// built-in laws (each run of the scenario runs it; its parameters per axis are the
    /// scenario's `gains.build`, else the PID gains of a `pid` run).
    #[arg(long, value_name = "LIB.so", conflicts_with = "controller_cmd")]
    pub controller_lib: Option<PathBuf>,
    /// The controller under test is this executable (run with `sh -c`), which speaks the
    /// link protocol itself; it finds the run's configuration in $HIL_RUN_CONFIG.
    #[arg(long, value_name = "CMD")]
    pub controller_cmd: Option<String>,
}

/// [`LoopArgs`] checked: the link and its deadline.
#[derive(Debug)]
pub struct Loop {
    pub link: LinkSpec,
    pub deadline_us: u64,
    pub safe_after_misses: u64,
    pub realtime: bool,
}

impl LoopArgs {
    /// Checks the link options (the scenario's own checks are `check_run_values`').
    pub fn validate(&self) -> Result<Loop> {
        let link = LinkSpec::parse(&self.link, self.can_fd)?;
        no_brs(self.can_fd_no_brs);
        let deadline_us = self.deadline_us.unwrap_or(default_deadline_us(&link));
        Ok(Loop {
            link,
            deadline_us,
            safe_after_misses: self.safe_after_misses,
            realtime: !self.no_rt,
        })
    }

    /// The build under test, loaded (a bad one fails naming its file before any work); after
    /// the scenario's checks, so a bad scenario is said first.
    pub fn build(&self) -> Result<Option<BuildArg>> {
        controller_build_arg(
            self.controller_lib.as_deref(),
            self.controller_cmd.as_deref(),
        )
    }
}

/// The verdict's options.
#[derive(Debug, clap::Args)]
pub struct VerdictArgs {
    /// Write a JUnit report (one test case per gate and per other failure) to this file.
    #[arg(long, value_name = "OUT.xml")]
    pub junit: Option<PathBuf>,
    /// A run that no gate of the scenario judged fails (exit 1) instead of ending
    /// `NOT JUDGED (no gates)` (exit 0).
    #[arg(long)]
    pub require_gates: bool,
    /// Run again, up to N more times, while the verdict is INCONCLUSIVE (exit 3: a gate
    /// failed only over a window the machine caused); the report lists every attempt.
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub retry_inconclusive: u32,
    /// Print only the verdict line.
    #[arg(long, short)]
    pub quiet: bool,
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    #[test]
    fn run_and_soak_take_the_same_loop_and_verdict_flags() {
        let shared = [
            "--link",
            "can:vcan0",
            "--can-fd",
            "--can-fd-no-brs",
            "--deadline-us",
            "700",
            "--safe-after-misses",
            "7",
            "--no-rt",
            "--controller-cmd",
            "./ctl",
            "--junit",
            "j.xml",
            "--require-gates",
            "--retry-inconclusive",
            "2",
            "-q",
        ];
        let r = super::super::run::Args::try_parse_from(["run", "s.json"].iter().chain(&shared))
            .expect("hil run");
        let s = super::super::soak::Args::try_parse_from(["soak", "s.json"].iter().chain(&shared))
            .expect("hil soak");
        assert_eq!(format!("{:?}", r.lp), format!("{:?}", s.lp));
        assert_eq!(format!("{:?}", r.verdict), format!("{:?}", s.verdict));
        assert_eq!(r.lp.deadline_us, Some(700));
        assert_eq!(r.lp.safe_after_misses, 7);
        assert_eq!(r.lp.controller_cmd.as_deref(), Some("./ctl"));
        assert_eq!(r.verdict.retry_inconclusive, 2);
        assert!(r.lp.can_fd_no_brs && r.lp.no_rt && r.verdict.require_gates && r.verdict.quiet);
        // A library and an executable at once: refused by both.
        let both = [
            "x",
            "s.json",
            "--controller-lib",
            "a.so",
            "--controller-cmd",
            "b",
        ];
        assert!(super::super::run::Args::try_parse_from(both).is_err());
        assert!(super::super::soak::Args::try_parse_from(both).is_err());
    }
}
