//! The iceoryx2 transport: zero-copy shared memory, one service per message kind, named per
//! run (`hil/<run-id>/<topic>`) so two runs, or parallel tests, never collide.
//!
//! Services of a run:
//!
//! | service | payload | publisher | subscribers |
//! |---|---|---|---|
//! | `sample` + event `sample-event` | [`SampleMsg`] | plant | controller, bridge |
//! | `command` + event `command-event` | [`CommandMsg`] | controller | plant, bridge |
//! | `truth` | [`TruthMsg`] | plant | bridge |
//! | `telemetry` | [`TelemetryMsg`] | controller | bridge |
//!
//! Waits use `ppoll` on the listener's file descriptor with the remaining time to the
//! deadline: iceoryx2's own timed waits round to milliseconds on this machine kind, `ppoll`
//! is precise (see `shared/notes/realtime-on-this-machine-kind.md`). This is what a WaitSet
//! does inside (it multiplexes the same descriptor), with one syscall less per wake-up.
//!
//! Every node uses this user's private iceoryx2 configuration ([`ipc_config`], module
//! [`private`]): its root in a 0700 directory of the user's, its files named with the user's
//! own prefix, the global management segment made 0600.
//!
//! In lockstep mode nothing may be lost: subscribers' buffers never overflow and a full buffer
//! makes the publisher wait. In real time the plant must never block: the oldest entry of a
//! full buffer is overwritten (and shows as a sequence gap at the receiver).

use std::fmt::Debug;
use std::os::fd::BorrowedFd;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;

use crate::link::{ControllerEnd, LinkError, PlantEnd};
use crate::wire::{CommandMsg, SampleMsg, TelemetryMsg, TruthMsg};
use rt::{monotonic_ns, wait_readable};

pub mod private;

/// This user's iceoryx2 configuration (the root and prefix of [`private`]), checked once per
/// process: an error names the directory and what was wrong with it.
pub fn ipc_config() -> Result<&'static Config, LinkError> {
    static CFG: std::sync::OnceLock<Result<Config, String>> = std::sync::OnceLock::new();
    CFG.get_or_init(|| {
        let root = private::root_dir();
        private::private_root(&root).map_err(|e| e.to_string())?;
        let iox = root.join("iceoryx2");
        let iox = format!("{}/", iox.display());
        let mut c = Config::default();
        let path = Path::new(iox.as_bytes())
            .map_err(|e| format!("iceoryx2 directory {iox}: not usable by iceoryx2: {e:?}"))?;
        c.global.set_root_path(&path);
        let prefix = private::prefix();
        c.global.prefix = FileName::new(prefix.as_bytes())
            .map_err(|e| format!("iceoryx2 prefix {prefix}: {e:?}"))?;
        Ok(c)
    })
    .as_ref()
    .map_err(|detail| LinkError::Open {
        transport: T,
        detail: detail.clone(),
    })
}

const T: &str = "iceoryx2";

/// How a run's services are set up. Every process of a run must use the same values.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct IpcConfig {
    /// Unique per run: part of every service name.
    pub run_id: String,
    /// Lossless, blocking delivery (lockstep) instead of overwrite-oldest (real time).
    pub lockstep: bool,
    /// Capacity of the bridge's subscriber buffers, in messages (4096 = 4 s at 1 kHz).
    pub monitor_buffer: usize,
    /// The run's key: every sample and command carries its keyed MAC, and one without it is
    /// refused (counted, never used). `None`: no MAC (tests, benchmarks).
    pub key: Option<crate::wire::LinkKey>,
}

impl IpcConfig {
    /// The defaults for a run id.
    pub fn new(run_id: impl Into<String>, lockstep: bool) -> Self {
        Self {
            run_id: run_id.into(),
            lockstep,
            monitor_buffer: 4096,
            key: None,
        }
    }

    /// The same, with the run's key.
    pub fn with_key(self, key: Option<crate::wire::LinkKey>) -> Self {
        Self { key, ..self }
    }

    /// `hil/<run-id>/<topic>`.
    pub fn service_name(&self, topic: &str) -> String {
        format!("hil/{}/{topic}", self.run_id)
    }
}

fn err_open(e: impl Debug) -> LinkError {
    LinkError::Open {
        transport: T,
        detail: format!("{e:?}"),
    }
}

/// An iceoryx2 node of one process. Creating it removes the resources of dead nodes left by a
/// killed run (iceoryx2's default), so a run after a `kill -9` starts cleanly.
#[derive(Debug)]
pub struct IpcNode {
    node: Node<ipc::Service>,
    cfg: IpcConfig,
}

impl IpcNode {
    /// Creates the node `name` for the run.
    pub fn open(name: &str, cfg: IpcConfig) -> Result<Self, LinkError> {
        set_log_level(LogLevel::Error);
        let config = ipc_config()?;
        let node = NodeBuilder::new()
            .name(&NodeName::new(name).map_err(err_open)?)
            .config(config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(err_open)?;
        // iceoryx2 creates the global management segment 0666: refuse another user's, make
        // ours private.
        let root = private::root_dir().join("iceoryx2");
        for dir in [std::path::Path::new("/dev/shm"), &root] {
            private::seal_global_segment(dir, &private::prefix()).map_err(|e| LinkError::Open {
                transport: T,
                detail: e.to_string(),
            })?;
        }
        Ok(Self { node, cfg })
    }

    fn service_name(&self, topic: &str) -> Result<ServiceName, LinkError> {
        ServiceName::new(&self.cfg.service_name(topic)).map_err(err_open)
    }

    fn pubsub<P: Debug + ZeroCopySend + Copy + 'static>(
        &self,
        topic: &str,
    ) -> Result<
        iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, P, ()>,
        LinkError,
    > {
        self.node
            .service_builder(&self.service_name(topic)?)
            .publish_subscribe::<P>()
            // Exactly one publisher per service, the process that owns it: a second process
            // (another command source) cannot open one (issue 14). A restarted controller
            // gets its publisher once the killed one's resources are removed
            // (`remove_dead_nodes`, done by the orchestrator before the restart).
            .max_publishers(1)
            .max_subscribers(4)
            .max_nodes(8)
            .history_size(0)
            .subscriber_max_buffer_size(self.cfg.monitor_buffer)
            .enable_safe_overflow(!self.cfg.lockstep)
            .open_or_create()
            .map_err(err_open)
    }

    fn publisher<P: Debug + ZeroCopySend + Copy + 'static>(
        &self,
        topic: &str,
    ) -> Result<Publisher<ipc::Service, P, ()>, LinkError> {
        self.pubsub::<P>(topic)?
            .publisher_builder()
            .max_loaned_samples(2)
            .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered)
            .create()
            .map_err(err_open)
    }

    fn subscriber<P: Debug + ZeroCopySend + Copy + 'static>(
        &self,
        topic: &str,
        buffer: usize,
    ) -> Result<Subscriber<ipc::Service, P, ()>, LinkError> {
        self.pubsub::<P>(topic)?
            .subscriber_builder()
            .buffer_size(buffer)
            .create()
            .map_err(err_open)
    }

    fn event(
        &self,
        topic: &str,
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>, LinkError> {
        self.node
            .service_builder(&self.service_name(topic)?)
            .event()
            .max_notifiers(4)
            .max_listeners(4)
            .max_nodes(8)
            .open_or_create()
            .map_err(err_open)
    }

    fn notifier(&self, topic: &str) -> Result<Notifier<ipc::Service>, LinkError> {
        self.event(topic)?
            .notifier_builder()
            .create()
            .map_err(err_open)
    }

    fn listener(&self, topic: &str) -> Result<Listener<ipc::Service>, LinkError> {
        self.event(topic)?
            .listener_builder()
            .create()
            .map_err(err_open)
    }

    /// The plant's end of the run.
    pub fn plant_end(&self) -> Result<IpcPlantEnd, LinkError> {
        Ok(IpcPlantEnd {
            sample_pub: self.publisher("sample")?,
            sample_event: self.notifier("sample-event")?,
            command_sub: self.subscriber("command", 64)?,
            command_event: self.listener("command-event")?,
            key: self.cfg.key.clone(),
            forged: 0,
        })
    }

    /// The plant's record of each period, to the bridge (whatever link closes the loop).
    pub fn truth_publisher(&self) -> Result<IpcPublisher<TruthMsg>, LinkError> {
        Ok(IpcPublisher(self.publisher("truth")?))
    }

    /// The controller's terms of each step, to the bridge (whatever link closes the loop).
    pub fn telemetry_publisher(&self) -> Result<IpcPublisher<TelemetryMsg>, LinkError> {
        Ok(IpcPublisher(self.publisher("telemetry")?))
    }

    /// The controller's end of the run. `busy_poll` spins on the subscriber instead of
    /// sleeping on the event.
    pub fn controller_end(&self, busy_poll: bool) -> Result<IpcControllerEnd, LinkError> {
        Ok(IpcControllerEnd {
            sample_sub: self.subscriber("sample", 64)?,
            sample_event: self.listener("sample-event")?,
            command_pub: self.publisher("command")?,
            command_event: self.notifier("command-event")?,
            busy_poll,
            key: self.cfg.key.clone(),
            forged: 0,
        })
    }

    /// The bridge's passive subscriptions to every service of the run.
    pub fn monitor(&self) -> Result<IpcMonitor, LinkError> {
        let n = self.cfg.monitor_buffer;
        Ok(IpcMonitor {
            samples: self.subscriber("sample", n)?,
            commands: self.subscriber("command", n)?,
            truth: self.subscriber("truth", n)?,
            telemetry: self.subscriber("telemetry", n)?,
        })
    }
}

fn send<P: Debug + ZeroCopySend + Copy>(
    publisher: &Publisher<ipc::Service, P, ()>,
    value: &P,
) -> Result<(), LinkError> {
    let sample = publisher.loan_uninit().map_err(|e| LinkError::Send {
        transport: T,
        detail: format!("loan: {e:?}"),
    })?;
    sample
        .write_payload(*value)
        .send()
        .map_err(|e| LinkError::Send {
            transport: T,
            detail: format!("{e:?}"),
        })?;
    Ok(())
}

fn receive<P: Debug + ZeroCopySend + Copy>(
    subscriber: &Subscriber<ipc::Service, P, ()>,
) -> Result<Option<P>, LinkError> {
    match subscriber.receive() {
        Ok(Some(s)) => Ok(Some(*s.payload())),
        Ok(None) => Ok(None),
        Err(e) => Err(LinkError::Receive {
            transport: T,
            detail: format!("{e:?}"),
        }),
    }
}

/// The listener's descriptor, borrowed for the duration of one wait.
#[allow(unsafe_code)]
fn wait_event(listener: &Listener<ipc::Service>, deadline_ns: u64) -> Result<bool, LinkError> {
    // SAFETY: the descriptor belongs to `listener`, which outlives this call; it is only
    // polled, never closed or read through this borrow.
    let fd = unsafe { BorrowedFd::borrow_raw(listener.file_descriptor().native_handle()) };
    let ready = wait_readable(fd, deadline_ns).map_err(|e| LinkError::Receive {
        transport: T,
        detail: format!("ppoll: {e}"),
    })?;
    if ready {
        // Drain the notifications; the data is in the subscriber.
        listener.try_wait(|_| {}).map_err(|e| LinkError::Receive {
            transport: T,
            detail: format!("{e:?}"),
        })?;
    }
    Ok(ready)
}

/// Receives from `sub`, sleeping on `listener` (or spinning) until `deadline_ns`.
fn recv_until<P: Debug + ZeroCopySend + Copy>(
    sub: &Subscriber<ipc::Service, P, ()>,
    listener: &Listener<ipc::Service>,
    deadline_ns: u64,
    busy_poll: bool,
) -> Result<Option<P>, LinkError> {
    loop {
        if let Some(v) = receive(sub)? {
            return Ok(Some(v));
        }
        if monotonic_ns() >= deadline_ns {
            return Ok(None);
        }
        if busy_poll {
            std::hint::spin_loop();
        } else {
            wait_event(listener, deadline_ns)?;
        }
    }
}

/// The plant's end over iceoryx2.
#[derive(Debug)]
pub struct IpcPlantEnd {
    sample_pub: Publisher<ipc::Service, SampleMsg, ()>,
    sample_event: Notifier<ipc::Service>,
    command_sub: Subscriber<ipc::Service, CommandMsg, ()>,
    command_event: Listener<ipc::Service>,
    key: Option<crate::wire::LinkKey>,
    /// Commands refused: their MAC was not the run key's.
    forged: u64,
}

/// A publisher of one record type (truth, telemetry) with no event.
#[derive(Debug)]
pub struct IpcPublisher<P: Debug + ZeroCopySend + Copy + 'static>(Publisher<ipc::Service, P, ()>);

impl<P: Debug + ZeroCopySend + Copy + 'static> IpcPublisher<P> {
    /// Publishes one record.
    pub fn send(&mut self, value: &P) -> Result<(), LinkError> {
        send(&self.0, value)
    }
}

impl PlantEnd for IpcPlantEnd {
    fn send_sample(&mut self, sample: &SampleMsg) -> Result<(), LinkError> {
        let mut s = *sample;
        if let Some(k) = &self.key {
            k.sign_sample(&mut s);
        }
        send(&self.sample_pub, &s)?;
        self.sample_event.notify().map_err(|e| LinkError::Send {
            transport: T,
            detail: format!("notify: {e:?}"),
        })?;
        Ok(())
    }

    fn recv_command(&mut self, deadline_ns: u64) -> Result<Option<CommandMsg>, LinkError> {
        loop {
            let got = recv_until(&self.command_sub, &self.command_event, deadline_ns, false)?;
            match (got, &self.key) {
                (Some(c), Some(k)) if !k.verify_command(&c) => {
                    // Not from the run's controller: refused, counted, never applied.
                    self.forged += 1;
                }
                (got, _) => return Ok(got),
            }
        }
    }

    fn forged(&self) -> u64 {
        self.forged
    }
}

/// The controller's end over iceoryx2.
#[derive(Debug)]
pub struct IpcControllerEnd {
    sample_sub: Subscriber<ipc::Service, SampleMsg, ()>,
    sample_event: Listener<ipc::Service>,
    command_pub: Publisher<ipc::Service, CommandMsg, ()>,
    command_event: Notifier<ipc::Service>,
    busy_poll: bool,
    key: Option<crate::wire::LinkKey>,
    /// Samples refused: their MAC was not the run key's.
    forged: u64,
}

impl ControllerEnd for IpcControllerEnd {
    fn recv_sample(&mut self, deadline_ns: u64) -> Result<Option<SampleMsg>, LinkError> {
        loop {
            let got = recv_until(
                &self.sample_sub,
                &self.sample_event,
                deadline_ns,
                self.busy_poll,
            )?;
            match (got, &self.key) {
                (Some(s), Some(k)) if !k.verify_sample(&s) => {
                    // Not from the run's plant: refused, counted, never stepped on.
                    self.forged += 1;
                }
                (got, _) => return Ok(got),
            }
        }
    }

    fn forged(&self) -> u64 {
        self.forged
    }

    fn send_command(&mut self, command: &CommandMsg) -> Result<(), LinkError> {
        let mut c = *command;
        if let Some(k) = &self.key {
            k.sign_command(&mut c);
        }
        send(&self.command_pub, &c)?;
        self.command_event.notify().map_err(|e| LinkError::Send {
            transport: T,
            detail: format!("notify: {e:?}"),
        })?;
        Ok(())
    }
}

/// The bridge's passive view of a run: it only subscribes, never publishes.
#[derive(Debug)]
pub struct IpcMonitor {
    samples: Subscriber<ipc::Service, SampleMsg, ()>,
    commands: Subscriber<ipc::Service, CommandMsg, ()>,
    truth: Subscriber<ipc::Service, TruthMsg, ()>,
    telemetry: Subscriber<ipc::Service, TelemetryMsg, ()>,
}

impl IpcMonitor {
    pub fn next_sample(&self) -> Result<Option<SampleMsg>, LinkError> {
        receive(&self.samples)
    }
    pub fn next_command(&self) -> Result<Option<CommandMsg>, LinkError> {
        receive(&self.commands)
    }
    pub fn next_truth(&self) -> Result<Option<TruthMsg>, LinkError> {
        receive(&self.truth)
    }
    pub fn next_telemetry(&self) -> Result<Option<TelemetryMsg>, LinkError> {
        receive(&self.telemetry)
    }
}

/// Removes the resources (shared memory, node and service files) of every dead iceoryx2 node
/// on the machine: nodes whose process died without removing them (a `kill -9`, a start
/// that was cut short). Alive nodes are never touched. Returns how many dead nodes were
/// removed; a node that cannot be removed (no permission, another process is removing it)
/// is skipped.
pub fn remove_dead_nodes() -> usize {
    set_log_level(LogLevel::Error);
    let Ok(config) = ipc_config() else {
        return 0;
    };
    let mut removed = 0;
    let _ = Node::<ipc::Service>::list(config, |state| {
        if let NodeState::Dead(view) = state {
            if view
                .blocking_remove_stale_resources(core::time::Duration::from_millis(500))
                .is_ok()
            {
                removed += 1;
            }
        }
        CallbackProgression::Continue
    });
    removed
}

/// The iceoryx2 services of the run `run_id` that exist on the machine (their names,
/// `hil/<run-id>/<topic>`): empty once every process of the run has ended and its resources
/// are removed.
pub fn run_services(run_id: &str) -> Vec<String> {
    set_log_level(LogLevel::Error);
    let prefix = IpcConfig::new(run_id, false).service_name("");
    let mut names = Vec::new();
    let Ok(config) = ipc_config() else {
        return names;
    };
    let _ = ipc::Service::list(config, |details| {
        let name = details.static_details.name().to_string();
        if name.starts_with(&prefix) {
            names.push(name);
        }
        CallbackProgression::Continue
    });
    names
}

/// The process ids of the iceoryx2 nodes on the machine, alive or dead (a dead node is one
/// whose resources are still there after its process died).
pub fn node_pids() -> Vec<u32> {
    use iceoryx2::node::NodeView;
    set_log_level(LogLevel::Error);
    let mut pids = Vec::new();
    let Ok(config) = ipc_config() else {
        return pids;
    };
    let _ = Node::<ipc::Service>::list(config, |state| {
        let id = match &state {
            NodeState::Alive(v) => Some(*v.id()),
            NodeState::Dead(v) => Some(*v.id()),
            _ => None,
        };
        if let Some(pid) = id.and_then(|id| id.pid::<ipc::Service>().ok()) {
            pids.push(pid.value() as u32);
        }
        CallbackProgression::Continue
    });
    pids
}
