//! `hil dbc` and `hil busload`: the CAN frame protocol as a DBC file, and its worst-case bus
//! load and response times.

use std::path::PathBuf;

use anyhow::{bail, Result};
use clap::Parser;

use super::{write_file, write_json};

#[derive(Debug, Parser)]
pub struct DbcArgs {
    /// The CAN FD frame set.
    #[arg(long)]
    pub fd: bool,
    /// With --fd: a keyed run's frame set, as `hil run --can-fd` sends it between the
    /// harness's own plant emulator and controller (each feedback and command frame carries
    /// the run's 16-byte MAC: docs/hil-fd-mac.dbc). Without it: the frame set a drive speaks.
    #[arg(long, requires = "fd")]
    pub mac: bool,
    /// Write it to this file instead of standard output.
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
}

#[derive(Debug, Parser)]
pub struct BusloadArgs {
    /// Nominal (arbitration) bitrate, bit/s.
    #[arg(long, default_value_t = 1_000_000, value_name = "B")]
    pub bitrate: u64,
    /// CAN FD data bitrate, bit/s.
    #[arg(long, default_value_t = 5_000_000, value_name = "B")]
    pub fd_bitrate: u64,
    /// The cycle period, us.
    #[arg(long, default_value_t = 1000, value_name = "P")]
    pub period_us: u64,
    /// Also write the numbers as JSON to this file.
    #[arg(long, value_name = "OUT")]
    pub json: Option<PathBuf>,
    /// CAN FD without bit-rate switching (as sent with HIL_CAN_FD_NO_BRS=1): the data
    /// phase at the nominal bitrate.
    #[arg(long)]
    pub can_fd_no_brs: bool,
}

pub fn dbc(a: DbcArgs) -> Result<bool> {
    let text = crate::can_tools::dbc_text(a.fd, a.mac);
    match a.out {
        Some(p) => write_file(&p, text.as_bytes())?,
        None => print!("{text}"),
    }
    Ok(true)
}

pub fn busload(a: BusloadArgs) -> Result<bool> {
    if a.bitrate == 0 || a.fd_bitrate == 0 || a.period_us == 0 {
        bail!("--bitrate, --fd-bitrate and --period-us must be positive");
    }
    // Without BRS the data phase runs at the nominal bitrate.
    let fd_bitrate = if a.can_fd_no_brs {
        a.bitrate
    } else {
        a.fd_bitrate
    };
    let r = crate::can_tools::busload(a.bitrate, fd_bitrate, a.period_us);
    if let Some(p) = &a.json {
        write_json(p, &r)?;
    }
    crate::can_tools::print_busload(&mut std::io::stdout().lock(), &r)?;
    Ok(true)
}
