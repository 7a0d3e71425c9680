//! Watching the processes of a run until it ends: the scenario's process faults done on time,
//! a death reported (the others stopped after a grace for the plant's watchdog), Ctrl-C
//! forwarded, memory and progress sampled, and what is late killed.

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use nix::sys::signal::Signal;
use rt::monotonic_ns;
use scenarios::plan::RunPlan;

use super::process_faults::{Action, ProcessFaults};
use super::processes::{status_text, Proc, Started};
use super::progress::{sample_memory, SoakProgress};
use super::{MemoryWatch, ProcessExit};
use crate::{RunConfig, RunFolder};

/// A run being watched.
pub(super) struct Watch<'a> {
    cfg: &'a RunConfig,
    cfg_path: &'a Path,
    folder: RunFolder,
    /// Past it every process is killed: three times the expected duration and a minute.
    limit: Instant,
    /// When a process died (not stopped by the orchestrator nor by a fault).
    died_at: Option<Instant>,
    /// The stop (SIGINT) was forwarded to the processes.
    forwarded: bool,
    /// The bridge (when started), the controller, the plant (when started).
    procs: Vec<Proc>,
    /// The controller's index in `procs`.
    ci: usize,
    has_plant: bool,
    /// The plan of the run.
    pub(super) plan: RunPlan,
    injector: ProcessFaults,
    /// Controllers replaced by a restart, as they ended.
    ended: Vec<ProcessExit>,
    memory: MemoryWatch,
    progress: Option<SoakProgress>,
    /// The plant's `t0`, once it has written it.
    t0_ns: Option<u64>,
    plant_done_at: Option<Instant>,
    last_mem: Instant,
    /// Soaks record the host's steal time, to tell a machine stall from a controller fault.
    steal: Option<run_folder::steal::StealWatch>,
}

/// What a watched run leaves: every process's exit, and the files of the run folder that
/// could not be written.
pub(super) struct Watched {
    pub(super) plan: RunPlan,
    pub(super) processes: Vec<ProcessExit>,
    pub(super) io_errors: Vec<anyhow::Error>,
}

impl<'a> Watch<'a> {
    /// Starts watching the processes just started, of a run expected to last `expected_s`.
    pub(super) fn new(
        cfg: &'a RunConfig,
        cfg_path: &'a Path,
        started: Started,
        expected_s: f64,
    ) -> Result<Self> {
        let Started {
            bridge,
            ctrl,
            plant,
        } = started;
        let folder = cfg.folder();
        let limit = Instant::now() + Duration::from_secs_f64(expected_s * 3.0 + 60.0);
        let mut died_at: Option<Instant> = None;
        let mut procs: Vec<Proc> = bridge.into_iter().collect();
        let ci = procs.len();
        procs.push(ctrl);
        let has_plant = plant.is_some();
        if let Some(p) = plant {
            procs.push(p);
        } else if !cfg.no_plant {
            died_at = Some(Instant::now());
        }
        let (_, plan) = cfg.plan()?;
        let injector = ProcessFaults::new(&plan.faults, &cfg.link, cfg.lockstep);
        let progress = cfg.soak.then(|| SoakProgress::new(plan.sample_count()));
        let steal = if cfg.soak {
            let path = folder.host_steal();
            Some(
                run_folder::steal::StealWatch::create(&path)
                    .with_context(|| format!("cannot create {}", path.display()))?,
            )
        } else {
            None
        };
        Ok(Self {
            cfg,
            cfg_path,
            folder,
            limit,
            died_at,
            forwarded: false,
            procs,
            ci,
            has_plant,
            plan,
            injector,
            ended: Vec::new(),
            memory: MemoryWatch::default(),
            progress,
            t0_ns: None,
            plant_done_at: None,
            last_mem: Instant::now(),
            steal,
        })
    }

    /// Watches until every process has ended (or the plant has, with the controller killed
    /// by a fault), every 5 ms.
    pub(super) fn watch(&mut self, stop: &AtomicBool) -> Result<()> {
        loop {
            if let Some(w) = self.steal.as_mut() {
                w.poll();
            }
            self.do_faults()?;
            let running = self.poll_exits()?;
            // The run ends with the plant (a killed controller may be waiting for its restart;
            // a stopped one is continued so that it sees the last sample and ends).
            let plant_done = self.has_plant && self.procs.last().is_some_and(|p| p.exit.is_some());
            if plant_done && self.plant_done_at.is_none() {
                self.plant_done_at = Some(Instant::now());
                self.procs[self.ci].signal_group(Signal::SIGCONT);
            }
            let ending = self
                .plant_done_at
                .is_some_and(|t| t.elapsed() > Duration::from_secs(3));
            if running == 0 || (plant_done && self.injector.killed_by_fault()) {
                if running > 0 {
                    for p in self.procs.iter_mut() {
                        p.signal(Signal::SIGINT);
                    }
                    for p in self.procs.iter_mut() {
                        let _ = p.child.wait().map(|s| p.exit = Some(s));
                    }
                }
                return Ok(());
            }
            if self.last_mem.elapsed() >= Duration::from_secs(1) {
                self.last_mem = Instant::now();
                sample_memory(&mut self.memory, &self.procs);
                if let Some(pg) = self.progress.as_mut() {
                    pg.update(&self.folder);
                }
            }
            self.stop_when_due(stop.load(Ordering::Relaxed), ending);
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Does the process faults whose time has come, by plant time (once the plant has said
    /// its `t0`); a crashed controller to restart is started again.
    fn do_faults(&mut self) -> Result<()> {
        if self.t0_ns.is_none() {
            self.t0_ns = self.folder.plant_start().get().map(|s| s.t0_ns);
        }
        if let Some(t0) = self.t0_ns {
            let now_s = (monotonic_ns() as f64 - t0 as f64) * 1e-9;
            match self.injector.poll(now_s, &self.procs[self.ci]) {
                Some(Action::Restart) => {
                    // The killed controller's publishers go first: each service admits one.
                    transport::ipc::remove_dead_nodes();
                    // Re-synchronisation: a fresh controller takes the newest sample.
                    let _ = std::fs::remove_file(self.folder.ready("controller"));
                    let old = std::mem::replace(
                        &mut self.procs[self.ci],
                        Proc::spawn_controller(self.cfg, self.cfg_path, true)?,
                    );
                    let mut r = old.result();
                    r.stopped = true;
                    self.ended.push(r);
                }
                Some(Action::Injected) | None => {}
            }
        }
        Ok(())
    }

    /// Polls every process; says a death (not caused by the scenario) once. Returns how many
    /// are still running.
    fn poll_exits(&mut self) -> Result<usize> {
        let mut running = 0;
        for (i, p) in self.procs.iter_mut().enumerate() {
            match p.poll()? {
                None => running += 1,
                // A death the scenario caused is a fault, not a failure.
                Some(_) if i == self.ci && self.injector.killed_by_fault() => p.stopped = true,
                Some(s) if !s.success() && !p.stopped && self.died_at.is_none() => {
                    eprintln!("hil run: the {} process died: {}", p.name, status_text(&s));
                    self.died_at = Some(Instant::now());
                }
                Some(_) => {}
            }
        }
        Ok(running)
    }

    /// Forwards the stop (SIGINT) once, when the run was interrupted, a process died (after
    /// the grace) or the plant is done; kills every process when the run is overdue.
    fn stop_when_due(&mut self, interrupted: bool, ending: bool) {
        // A death: give the plant's watchdog 200 ms to act, then stop the rest.
        let grace_over = self
            .died_at
            .is_some_and(|t| t.elapsed() > Duration::from_millis(200));
        if (interrupted || grace_over || ending) && !self.forwarded {
            self.forwarded = true;
            // A controller stopped by a hang fault must run again to stop.
            self.procs[self.ci].signal_group(Signal::SIGCONT);
            for p in self.procs.iter_mut() {
                p.signal(Signal::SIGINT);
            }
        }
        if Instant::now() > self.limit
            || self
                .died_at
                .is_some_and(|t| t.elapsed() > Duration::from_secs(10))
            || self
                .plant_done_at
                .is_some_and(|t| t.elapsed() > Duration::from_secs(10))
        {
            for p in self.procs.iter_mut() {
                p.signal(Signal::SIGKILL);
            }
        }
    }

    /// The end of the watch: the progress line finished, and the run folder's `memory.json`,
    /// `process-faults.json` and `processes.json` written.
    pub(super) fn finish(mut self) -> Watched {
        if let Some(pg) = self.progress.take() {
            pg.finish(&self.folder);
        }
        let mut processes: Vec<ProcessExit> = self.ended;
        processes.extend(self.procs.iter().map(|p| p.result()));
        // A run folder that cannot be written (a full disk) still gives a report: each file
        // that cannot be written is an I/O error of the run, said in the report.
        let mut io_errors: Vec<anyhow::Error> = Vec::new();
        for written in [
            self.folder.memory().write(&self.memory),
            self.folder.process_faults().write(&self.injector.log),
            self.folder.processes().write(&processes),
        ] {
            if let Err(e) = written {
                io_errors.push(e);
            }
        }
        Watched {
            plan: self.plan,
            processes,
            io_errors,
        }
    }
}
