//! Starting the processes of a run and stopping them: the run folder's first files, the
//! bridge, the controller and the plant started in their order, each waited for until ready.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use nix::sys::signal::Signal;
use nix::unistd::Pid;

use super::ProcessExit;
use crate::RunConfig;

/// An exit status for people: `exit 1`, `killed by SIGKILL`.
pub(super) fn status_text(s: &ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (s.code(), s.signal()) {
        (Some(c), _) => format!("exit {c}"),
        (None, Some(sig)) => match Signal::try_from(sig) {
            Ok(sg) => format!("killed by {sg:?}"),
            Err(_) => format!("killed by signal {sig}"),
        },
        _ => "unknown".into(),
    }
}

/// A process of a run, started by the orchestrator.
pub(super) struct Proc {
    pub(super) name: &'static str,
    pub(super) child: Child,
    pub(super) exit: Option<ExitStatus>,
    pub(super) stopped: bool,
}

impl Proc {
    pub(super) fn spawn(name: &'static str, cfg_path: &Path) -> Result<Self> {
        Self::spawn_restarted(name, cfg_path, false)
    }

    /// `restart`: a controller restarted after a crash fault ([`crate::CONTROLLER_RESTART_ENV`]).
    fn spawn_restarted(name: &'static str, cfg_path: &Path, restart: bool) -> Result<Self> {
        use std::os::unix::process::CommandExt;
        let exe = std::env::current_exe().context("cannot find the hil executable")?;
        let mut cmd = Command::new(exe);
        if restart {
            cmd.env(crate::CONTROLLER_RESTART_ENV, "1");
        }
        let child = cmd
            .arg(name)
            // Over the environment, not the command line: the run's folder and id stay out
            // of `ps` (issue 14).
            .env("HIL_RUN_CONFIG", cfg_path)
            // It stops when this process dies (see `crate::stop_with_orchestrator`).
            .env(crate::ORCHESTRATOR_PID_ENV, std::process::id().to_string())
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            // Its own process group: a fault's SIGSTOP/SIGKILL reaches it and its children.
            .process_group(0)
            .spawn()
            .with_context(|| format!("cannot start the {name} process"))?;
        Ok(Self {
            name,
            child,
            exit: None,
            stopped: false,
        })
    }

    pub(super) fn poll(&mut self) -> Result<Option<ExitStatus>> {
        if self.exit.is_none() {
            self.exit = self.child.try_wait()?;
        }
        Ok(self.exit)
    }

    /// The controller under test: `hil controller`, or the user's executable (`sh -c`), which
    /// gets the run's configuration in `HIL_RUN_CONFIG` (see docs/soak.md).
    pub(super) fn spawn_controller(
        cfg: &RunConfig,
        cfg_path: &Path,
        restart: bool,
    ) -> Result<Self> {
        use std::os::unix::process::CommandExt;
        let Some(crate::ControllerBuild::Command { command }) = &cfg.controller_build else {
            return Self::spawn_restarted("controller", cfg_path, restart);
        };
        let mut cmd = Command::new("sh");
        if restart {
            cmd.env(crate::CONTROLLER_RESTART_ENV, "1");
        }
        let child = cmd
            .arg("-c")
            .arg(command)
            .env("HIL_RUN_CONFIG", cfg_path)
            .env("HIL_RUN_DIR", &cfg.run_dir)
            .env("HIL_RUN_ID", &cfg.run_id)
            .env("HIL_LINK", cfg.link.name())
            .env("HIL_READY_FILE", cfg.folder().ready("controller"))
            .env(crate::ORCHESTRATOR_PID_ENV, std::process::id().to_string())
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .process_group(0)
            .spawn()
            .with_context(|| format!("cannot start the controller command `{command}`"))?;
        Ok(Self {
            name: "controller",
            child,
            exit: None,
            stopped: false,
        })
    }

    pub(super) fn signal(&mut self, sig: Signal) {
        if self.exit.is_none() {
            self.stopped = true;
            self.signal_group(sig);
        }
    }

    /// Signals the process's group (a fault: not a stop by the orchestrator).
    pub(super) fn signal_group(&self, sig: Signal) {
        if self.exit.is_none() {
            let _ = nix::sys::signal::killpg(Pid::from_raw(self.child.id() as i32), sig);
        }
    }

    pub(super) fn pid(&self) -> u32 {
        self.child.id()
    }

    pub(super) fn result(&self) -> ProcessExit {
        ProcessExit {
            name: self.name.to_string(),
            status: self
                .exit
                .map(|s| status_text(&s))
                .unwrap_or_else(|| "running".into()),
            success: self.exit.is_some_and(|s| s.success()),
            stopped: self.stopped,
            pid: Some(self.pid()),
        }
    }
}

/// Waits for the processes' `.ready` files: `Ok(true)` when all are ready, `Ok(false)` when
/// the run was interrupted (Ctrl-C) meanwhile.
fn wait_ready(cfg: &RunConfig, procs: &mut [&mut Proc], stop: &AtomicBool) -> Result<bool> {
    let t0 = Instant::now();
    loop {
        let mut all = true;
        for p in procs.iter_mut() {
            if let Some(s) = p.poll()? {
                bail!(
                    "the {} process ended while starting: {}",
                    p.name,
                    status_text(&s)
                );
            }
            all &= cfg.folder().ready(p.name).exists();
        }
        if all {
            return Ok(true);
        }
        if stop.load(Ordering::Relaxed) {
            return Ok(false);
        }
        if t0.elapsed() > Duration::from_secs(30) {
            bail!("the processes did not get ready within 30 s");
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Stops processes that were started: SIGINT (each removes its own iceoryx2 resources), then
/// SIGKILL to one that has not ended within 5 s.
pub(super) fn stop_started(procs: &mut [Proc]) {
    for p in procs.iter_mut() {
        p.signal_group(Signal::SIGCONT);
        p.signal(Signal::SIGINT);
    }
    let t0 = Instant::now();
    while procs.iter_mut().any(|p| !matches!(p.poll(), Ok(Some(_)))) {
        if t0.elapsed() > Duration::from_secs(5) {
            for p in procs.iter_mut() {
                p.signal(Signal::SIGKILL);
                if let Ok(s) = p.child.wait() {
                    p.exit = Some(s);
                }
            }
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Writes the run folder's first files: the scenario it runs (the processes and `hil report`
/// read this copy) and `run.json`. Returns the path of `run.json`.
pub(super) fn write_run_folder(cfg: &RunConfig, scenario: &scenarios::Scenario) -> Result<PathBuf> {
    std::fs::create_dir_all(&cfg.run_dir)
        .with_context(|| format!("cannot create {}", cfg.run_dir.display()))?;
    // The folder holds the scenario it ran: the processes and `hil report` read this copy.
    let folder = cfg.folder();
    crate::write_atomic(
        &folder.scenario(),
        format!("{}\n", serde_json::to_string_pretty(scenario)?).as_bytes(),
    )?;
    let cfg_path = folder.run_config().path().to_path_buf();
    folder.run_config().write(cfg)?;
    Ok(cfg_path)
}

/// The processes of a run, started and ready.
pub(super) struct Started {
    pub(super) bridge: Option<Proc>,
    pub(super) ctrl: Proc,
    /// `None` on the bench (`no_plant`).
    pub(super) plant: Option<Proc>,
}

/// How the start of a run went.
pub(super) enum Start {
    Running(Started),
    /// Ctrl-C before the loop started: the processes started so far.
    Interrupted(Vec<Proc>),
}

/// Starts the bridge (with `with_bridge`) and the controller, waits until they are ready, then
/// starts the plant. On the bench the controller starts the cycles itself, so the bridge is
/// ready before it. A process that cannot start is an error: the others are killed.
pub(super) fn start_processes(
    cfg: &RunConfig,
    cfg_path: &Path,
    stop: &AtomicBool,
) -> Result<Start> {
    let mut bridge = if cfg.with_bridge {
        Some(Proc::spawn("bridge", cfg_path)?)
    } else {
        None
    };
    let mut ctrl = Proc::spawn_controller(cfg, cfg_path, false)?;
    let mut ready = Ok(true);
    if cfg.no_plant {
        // The controller starts the cycles itself: it needs the bridge listening first.
        if let Some(b) = bridge.as_mut() {
            ready = wait_ready(cfg, &mut [b], stop);
        }
    }
    if matches!(ready, Ok(true)) {
        ready = match bridge.as_mut() {
            Some(b) => wait_ready(cfg, &mut [b, &mut ctrl], stop),
            None => wait_ready(cfg, &mut [&mut ctrl], stop),
        };
    }
    let plant = match ready {
        Ok(true) if cfg.no_plant => None,
        Ok(true) => Some(Proc::spawn("plant", cfg_path)?),
        Ok(false) => {
            // Ctrl-C before the loop started: a report that says so, not an error.
            let started: Vec<Proc> = bridge.into_iter().chain([ctrl]).collect();
            return Ok(Start::Interrupted(started));
        }
        Err(e) => {
            // A harness process that cannot start is an error, not a verdict: stop the rest.
            for p in [bridge.as_mut(), Some(&mut ctrl)].into_iter().flatten() {
                p.signal(Signal::SIGKILL);
                let _ = p.child.wait();
            }
            return Err(e.context(format!("run {} could not start", cfg.run_id)));
        }
    };
    Ok(Start::Running(Started {
        bridge,
        ctrl,
        plant,
    }))
}
