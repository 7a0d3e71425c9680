//! `hil plant|controller|bridge [--config run.json]`: one process of a real-time run, started
//! by the orchestrator (`hil run`, `hil soak`); hidden from the help. The orchestrator hands
//! the configuration's path over `HIL_RUN_CONFIG` (the environment of the process, which only
//! its user can read), so the run's folder and id never show in `ps`.

use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;

use anyhow::{Context, Result};
use clap::Parser;

use runtime::{stop_flag, RunConfig};

#[derive(Debug, Parser)]
pub struct Args {
    /// The run's `run.json`; default: `$HIL_RUN_CONFIG`.
    #[arg(long)]
    pub config: Option<PathBuf>,
}

/// The variable that carries the path of a process's `run.json`.
pub const RUN_CONFIG_ENV: &str = "HIL_RUN_CONFIG";

/// Runs one process of a real-time run and records its CPU use.
pub fn run<T>(
    name: &'static str,
    a: Args,
    run: impl FnOnce(&RunConfig, &AtomicBool) -> Result<T>,
) -> Result<bool> {
    let started = std::time::Instant::now();
    let stop = stop_flag()?;
    runtime::stop_with_orchestrator()?;
    let config = match a.config {
        Some(c) => c,
        None => std::env::var_os(RUN_CONFIG_ENV)
            .filter(|c| !c.is_empty())
            .map(PathBuf::from)
            .with_context(|| format!("{name}: give --config run.json or set {RUN_CONFIG_ENV}"))?,
    };
    let config: &Path = &config;
    let cfg = RunConfig::load(config)?;
    run(&cfg, &stop).context(name)?;
    runtime::write_cpu_use(&cfg, name, started)?;
    Ok(true)
}
