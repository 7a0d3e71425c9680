//! The lockstep runner: plant and controller in one thread, one period after the other, as
//! fast as the CPU allows. Bit-for-bit reproducible for a given scenario, seed and binary.

use cycle::{
    ControllerRx, ControllerRxConfig, DeadlinePolicy, PeriodStart, PlantCycle, PlantCycleConfig,
    RxDecision, RxPolicy, SeqOrigin,
};
use plant_emulator::{AxisSample, PlantError};
use transport::link::{ControllerEnd, PlantEnd};
use transport::wire::{CommandMsg, SampleMsg};
use transport::AXES;

use crate::node::{AxisStep, ControllerNode, PlantNode};
use scenarios::plan::RunPlan;

/// One axis at one sample: the plant's truth and sensors, and what the controller did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AxisRow {
    pub plant: AxisSample,
    pub step: AxisStep,
    /// What the plant's drive was given over the period (the held command, zero in the safe
    /// state, after the actuator faults); the controller's demand is `step.output.u`.
    pub applied_u: f64,
}

/// One period of a run.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TraceRow {
    pub k: u64,
    pub t_ns: u64,
    /// `None` for an axis not in the run, or every axis of a period without the plant's truth.
    pub axes: [Option<AxisRow>; AXES],
    /// The controller's telemetry of this period is missing (a skipped stale sample, a lost
    /// record): every `step` is then meaningless, written as empty cells and left out of the
    /// metrics, never taken as zeros.
    pub missing_telemetry: bool,
}

/// Everything a run produced.
#[derive(Debug, Clone)]
pub struct RunRecord {
    pub rows: Vec<TraceRow>,
    /// A controller build's contract over the run; `None` for the built-in laws.
    pub build: Option<crate::node::BuildRun>,
    /// The step of the controller build that failed (an error code, a non-finite command):
    /// the run stopped there, `rows` end with the period before.
    pub controller_failure: Option<controller_ffi::StepFailure>,
    /// What the scenario's loss faults did (`None` when it has none that a lockstep run
    /// applies).
    pub link_losses: Option<LinkLosses>,
}

/// What a lockstep run's loss faults (`link_drop`, `link_burst_loss`, and on a CAN wire
/// `can_bus_off`) did to the loop, counted by the plant and the controller as the processes
/// count them.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct LinkLosses {
    /// Samples the link lost (never reached the controller).
    pub samples_lost: u64,
    /// Commands the link lost (computed, never reached the plant).
    pub commands_lost: u64,
    /// Periods the plant got no command for and held the last one (or zero when safe).
    pub periods_without_command: u64,
    /// Samples the controller never received, by its own count (sequence gaps).
    pub controller_lost_samples: u64,
    /// Times the plant's watchdog put it in its safe state, and times it left it.
    pub safe_state_entries: u64,
    pub safe_state_exits: u64,
}

impl RunRecord {
    /// Time of the first sample whose state or command is not finite, if any.
    pub fn diverged_at_s(&self) -> Option<f64> {
        self.rows
            .iter()
            .find(|r| {
                r.axes.iter().flatten().any(|a| {
                    !(a.plant.angle_rad.is_finite()
                        && a.plant.rate_rad_s.is_finite()
                        && (r.missing_telemetry || a.step.output.u.is_finite()))
                })
            })
            .map(|r| r.t_ns as f64 * 1e-9)
    }
}

/// How the lockstep runner carries samples and commands between the cores.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Wire {
    /// The wire types as they are (what iceoryx2 carries).
    #[default]
    Direct,
    /// Through the CAN frame protocol: every sample and command is encoded into frames and
    /// decoded again, exactly as the SocketCAN link does, so the run equals a CAN run.
    Can(transport::can::Variant),
}

impl Wire {
    /// Whether a lockstep run over this wire applies `fault`: the losses (`link_drop`,
    /// `link_burst_loss`, and on a CAN wire `can_bus_off`), by plant time; see
    /// `faults::FaultyPlantEnd::lockstep`. The plant-side faults always apply (they are in
    /// the plant node).
    pub fn applies(self, fault: &faults::Fault) -> bool {
        faults::applies_in_lockstep(fault, matches!(self, Wire::Can(_)))
    }
}

/// A run that cannot be executed.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    Plant(#[from] PlantError),
    /// The scenario does not fit the CAN protocol's fixed scaling, or a frame was refused.
    #[error("CAN protocol: {0}")]
    Can(String),
    /// The controller build failed a step.
    #[error("controller: {0}")]
    Controller(String),
    /// The in-memory link between the nodes refused a message.
    #[error("link: {0}")]
    Link(#[from] transport::link::LinkError),
}

/// Checks that every axis's sensors match the CAN protocol's fixed scaling (the feedback
/// frames carry encoder counts and gyro LSB, so both sensors must be on, at the protocol's
/// resolutions).
pub fn check_can_scaling(plan: &RunPlan) -> Result<(), RunError> {
    for (i, ax) in plan.plant.axes.iter().enumerate() {
        let Some(ax) = ax else { continue };
        let name = plant_emulator::Axis::NAMES[i];
        let s = &ax.sensors;
        if !s.encoder.enabled || !s.gyro.enabled {
            return Err(RunError::Can(format!(
                "axis {name}: the CAN feedback frames carry encoder counts and gyro LSB, so sensors.encoder.enabled and sensors.gyro.enabled must be true"
            )));
        }
        transport::can::protocol::check_sample_scaling(
            s.encoder.resolution_deg,
            s.gyro.resolution_dps,
        )
        .map_err(|e| RunError::Can(format!("axis {name}: {e}")))?;
    }
    Ok(())
}

/// Runs one plan in lockstep: per period, sample at `t_k`, control, record, hold `u_k`
/// over `[t_k, t_k + Ts)`. The last sample (k = N) is recorded but not stepped past. Each
/// period goes through the same state machines as the processes (`cycle::PlantCycle` and
/// `cycle::ControllerRx`, lockstep policies), the command arriving on time.
///
/// Allocation-free per period: the rows are reserved up front.
pub fn run_lockstep(plan: &RunPlan) -> Result<RunRecord, RunError> {
    run_lockstep_over(plan, Wire::Direct)
}

/// [`run_lockstep`] with the samples and commands carried as `wire` carries them.
pub fn run_lockstep_over(plan: &RunPlan, wire: Wire) -> Result<RunRecord, RunError> {
    let ctrl = ControllerNode::new(plan.laws.clone(), plan.plant.period_ns as f64 * 1e-9);
    run_lockstep_with(plan, wire, ctrl)
}

/// The trace row of a period: the plant's truth and what the controller did on each axis
/// (`None`: it did not step, and its cells are missing, never zero).
fn trace_row(
    truth: &plant_emulator::PlantSample,
    steps: Option<[Option<crate::node::AxisStep>; AXES]>,
    applied_u: [f64; AXES],
) -> TraceRow {
    let mut row = TraceRow {
        k: truth.k,
        t_ns: truth.t_ns,
        axes: [None; AXES],
        missing_telemetry: steps.is_none(),
    };
    let steps = steps.unwrap_or([None; AXES]);
    for (((slot, p), step), applied_u) in row
        .axes
        .iter_mut()
        .zip(truth.axes)
        .zip(steps)
        .zip(applied_u)
    {
        *slot = p.map(|plant| AxisRow {
            plant,
            step: step.unwrap_or_default(),
            applied_u,
        });
    }
    row
}

/// The plant's period in `hil sim`: lockstep, nothing waited for (each command is there,
/// unless a loss fault dropped it), with the plan's watchdog (`hil run --lockstep`'s).
fn sim_cycle_config(plan: &RunPlan) -> PlantCycleConfig {
    PlantCycleConfig {
        policy: DeadlinePolicy::Lockstep { peer_timeout_ns: 0 },
        safe_after_misses: plan.safe_after_misses,
        rearm_after_commands: plan.rearm_after_commands,
    }
}

/// The controller's sample selection in `hil sim`: lockstep, counted from k = 0.
fn sim_rx_config(n: u64) -> ControllerRxConfig {
    ControllerRxConfig {
        policy: RxPolicy::Lockstep,
        origin: SeqOrigin::FromZero,
        peer_timeout_ns: 0,
        sample_count: n,
    }
}

/// The CAN frame protocol between the nodes (`Wire::Can`): each sample and command is encoded
/// into frames and decoded again, with each direction's counters, as the SocketCAN ends do.
struct CanWire {
    v: transport::can::Variant,
    sample_tx: transport::can::protocol::TxCounters,
    asm: transport::can::protocol::SampleAssembler,
    command_tx: transport::can::protocol::TxCounters,
    dec: transport::can::protocol::CommandDecoder,
}

fn can_err(e: transport::can::CanError) -> RunError {
    RunError::Can(e.to_string())
}

impl CanWire {
    fn new(plan: &RunPlan, v: transport::can::Variant) -> Result<Self, RunError> {
        check_can_scaling(plan)?;
        Ok(Self {
            v,
            sample_tx: Default::default(),
            asm: transport::can::protocol::SampleAssembler::new(
                v,
                plan.present_axes(),
                plan.plant.period_ns,
            ),
            command_tx: Default::default(),
            dec: transport::can::protocol::CommandDecoder::new(v),
        })
    }

    /// Sample `k` through the frames, as the controller's end assembles it.
    fn sample(&mut self, sample: &SampleMsg, k: u64) -> Result<SampleMsg, RunError> {
        let mut got = None;
        for f in transport::can::protocol::encode_sample(self.v, sample, &mut self.sample_tx).iter()
        {
            if let Some(s) = self.asm.push(f).map_err(can_err)? {
                got = Some(s);
            }
        }
        got.ok_or_else(|| RunError::Can(format!("sample {k} did not decode")))
    }

    /// The command answering sample `k` through its frame, as the plant's end decodes it.
    fn command(&mut self, cmd: &CommandMsg, k: u64) -> Result<CommandMsg, RunError> {
        let f = transport::can::protocol::encode_command(self.v, cmd, &mut self.command_tx);
        self.dec
            .push(&f, k)
            .map_err(can_err)?
            .ok_or_else(|| RunError::Can(format!("command {k} did not decode")))
    }
}

/// What the controller's node did in a period.
// Returned by value and matched at once, never stored: boxing the steps would allocate in
// every period.
#[allow(clippy::large_enum_variant)]
enum CtrlPeriod {
    /// It stepped on the period's sample and sent its command.
    Stepped([Option<AxisStep>; AXES]),
    /// No sample reached it (lost by a fault).
    Idle,
    /// The controller build failed its step: the run ends here.
    Failed(controller_ffi::StepFailure),
}

/// The controller's side of period `k`, as `hil controller` does it in lockstep: the sample
/// received (through the frames on a CAN wire), stepped on, the command sent back.
fn controller_period(
    k: u64,
    ctrl: &mut ControllerNode,
    rx: &mut ControllerRx,
    end: &mut transport::link::inproc::InprocControllerEnd,
    can: &mut Option<CanWire>,
) -> Result<CtrlPeriod, RunError> {
    let Some(mut sample) = end.recv_sample(0)? else {
        return Ok(CtrlPeriod::Idle);
    };
    if let Some(c) = can.as_mut() {
        sample = c.sample(&sample, k)?;
    }
    rx.received(sample, 0);
    let RxDecision::Step(sample) = rx.take() else {
        return Ok(CtrlPeriod::Idle);
    };
    let (mut cmd, steps) = match ctrl.step(&sample) {
        Ok(x) => x,
        Err(e) => match e.step_failure() {
            Some(f) => return Ok(CtrlPeriod::Failed(f)),
            None => return Err(RunError::Controller(e.to_string())),
        },
    };
    rx.stamp(&mut cmd);
    cmd.seal();
    if let Some(c) = can.as_mut() {
        cmd = c.command(&cmd, k)?;
    }
    end.send_command(&cmd)?;
    Ok(CtrlPeriod::Stepped(steps))
}

/// [`run_lockstep_over`] with a given controller ([`ControllerNode::of_plan`]: the built-in
/// laws or a controller build, behind the same interface).
pub fn run_lockstep_with(
    plan: &RunPlan,
    wire: Wire,
    mut ctrl: ControllerNode,
) -> Result<RunRecord, RunError> {
    let mut plant = PlantNode::of_plan(plan)?.with_command_delay(plan.command_delay_periods);
    let n = plan.sample_count();
    // Grown as the run goes: a long duration must not reserve memory per period up front.
    let mut rows = Vec::with_capacity(n.min(1 << 16) as usize);
    let mut can = match wire {
        Wire::Direct => None,
        Wire::Can(v) => Some(CanWire::new(plan, v)?),
    };
    // The state machines of `hil plant` and `hil controller`, lockstep: each period's command
    // arrives on time, so the run is the processes' lockstep run.
    let mut cycle = PlantCycle::new(sim_cycle_config(plan));
    let mut rx = ControllerRx::new(sim_rx_config(n), 0);
    // The nodes talk through an in-memory link with the plant's link faults around its end,
    // as `hil plant` does (lockstep: the losses, by plant time; on a CAN wire a `can_bus_off`
    // too), so a scheduled outage is the same periods here and over a real bus. One thread
    // drives both ends: every receive polls (deadline 0) and finds what was just sent.
    let (plant_end, mut ctrl_end) = transport::link::inproc::pair(4)?;
    let mut link =
        faults::FaultyPlantEnd::lockstep(plant_end, &plan.faults, plan.seed, can.is_some());
    // Samples and commands the link lost.
    let mut lost = [0u64; 2];
    for k in 0..n {
        let wake = cycle.begin(PeriodStart {
            k,
            planned_ns: 0,
            wake_ns: 0,
            last: k + 1 == n,
            aborting: false,
        });
        let (mut sample, truth) = plant.sample();
        sample.flags |= wake.sample_flags;
        sample.seal();
        link.send_sample(&sample)?;
        let _ = cycle.sample_sent(sample.seq, 0);
        let steps = match controller_period(k, &mut ctrl, &mut rx, &mut ctrl_end, &mut can)? {
            CtrlPeriod::Stepped(steps) => Some(steps),
            CtrlPeriod::Idle => None,
            // The build failed this step: the run ends here, the failure recorded.
            CtrlPeriod::Failed(f) => return Ok(finished(rows, &ctrl, Some(f), None)),
        };
        while let Some(cmd) = link.recv_command(0)? {
            if cycle.command(&cmd, 0) == cycle::CommandVerdict::Accepted {
                break;
            }
        }
        if link.period_lost() {
            cycle.lost_on_link();
        }
        let ev = link.take_events();
        lost[0] += faults::link_events::count(0, ev, 0);
        lost[1] += faults::link_events::count(0, ev, 1);
        let end = cycle
            .end()
            .map_err(|e| RunError::Controller(e.to_string()))?;
        // What the drive is given over the period (as `hil plant` records it).
        let applied_u = if end.apply {
            plant.apply_u(end.demand)
        } else {
            end.demand
        };
        rows.push(trace_row(&truth, steps, applied_u));
    }
    let losses = link_losses(plan, can.is_some(), lost, &cycle, &rx);
    Ok(finished(rows, &ctrl, None, losses))
}

/// What the loss faults did, when the plan has any that a lockstep run applies.
fn link_losses(
    plan: &RunPlan,
    can: bool,
    lost: [u64; 2],
    cycle: &PlantCycle,
    rx: &ControllerRx,
) -> Option<LinkLosses> {
    let applied = plan
        .faults
        .iter()
        .any(|e| faults::applies_in_lockstep(&e.fault, can));
    applied.then(|| {
        let c = cycle.counters();
        LinkLosses {
            samples_lost: lost[0],
            commands_lost: lost[1],
            periods_without_command: c.deadline_misses,
            controller_lost_samples: rx.counters().gaps,
            safe_state_entries: c.safe_state_entries,
            safe_state_exits: c.safe_state_exits,
        }
    })
}

/// The record of a run that ended (at its last period, or at a build's failed step).
fn finished(
    rows: Vec<TraceRow>,
    ctrl: &ControllerNode,
    controller_failure: Option<controller_ffi::StepFailure>,
    link_losses: Option<LinkLosses>,
) -> RunRecord {
    RunRecord {
        rows,
        build: ctrl.build_run(),
        controller_failure,
        link_losses,
    }
}
