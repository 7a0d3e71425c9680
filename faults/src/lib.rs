//! Fault injection: the faults a scenario schedules, and their effects as pure functions of
//! the plant time, so the same schedule gives the same faults in a lockstep simulation and in
//! a real-time run.
//!
//! A scenario's `faults` list holds [`FaultEntry`]s: a start, a duration and a [`Fault`].
//! Where each class acts:
//!
//! - plant and sensor faults ([`Fault::is_plant`]): [`PlantFaults`], between the plant's
//!   `measure`/`step` and the link, in the plant process (and in `hil sim`);
//! - link faults ([`Fault::is_link`]): [`FaultyPlantEnd`], a [`PlantEnd`] wrapping the real
//!   transport on the plant's side, so both directions of the link are hit where the plant
//!   sends and receives;
//! - process faults ([`Fault::is_process`]): the orchestrator stops, kills and restarts the
//!   controller process (`SIGSTOP`, `SIGKILL`), whatever the controller is;
//! - CAN faults ([`Fault::is_can`]): the orchestrator acts on the bus (error frames,
//!   the interface taken down as a bus-off).
//!
//! All randomness (which sample a 30 % drop hits, which bit a corruption flips) comes from a
//! ChaCha8 stream keyed by the run's seed and the fault's index.
//!
//! Each fault kind owns, in this crate, its definition (a [`Fault`] variant, with its `kind`,
//! `class`, `axis`, whether it expects the safe state), its effect ([`PlantFaults`],
//! [`FaultyPlantEnd`]), and its detection and text ([`detect`]: from the typed evidence of
//! its window, [`FaultEvidence`], whether it was seen and what was seen). The soak analysis
//! gathers the evidence; the report renders it.
//!
//! To add a fault:
//! 1. `faults/src/lib.rs`: the variant in [`Fault`] and its arms in `kind`, `class`, `axis`
//!    (and `expects_safe_state`), its validation in [`validate`], and its effect in
//!    [`PlantFaults`] (plant, sensor, actuator faults) or [`FaultyPlantEnd`] (link faults);
//!    a new kind of link event is a bit in [`link_events`] and a field of
//!    [`LinkEventCounts`];
//! 2. `faults/src/detect.rs`: its arm in [`Fault::detect`] (the compiler asks for it), from
//!    the [`FaultEvidence`] fields (a new kind of evidence is a field there, gathered in
//!    `analysis/src/soak/analysis.rs`, `Analyzer::faults`);
//! 3. process and bus faults only: what the orchestrator does at its start and end,
//!    `runtime/src/orchestrate.rs`, `ProcessFaults::poll`;
//! 4. the scenario schema, `scenarios/schema.json` (`hil schema`; the `schema_agrees` test
//!    checks it), and `docs/soak.md`'s list of faults.

pub mod detect;
mod link;
mod plant;

pub use link::{applies_in_lockstep, link_events, FaultyPlantEnd};
pub use plant::PlantFaults;

pub use detect::{Detection, Excuses, FaultEvidence, LinkEventCounts};

use plant_emulator::{Axis, AxisModifiers, PlantSample};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use thiserror::Error;
use transport::link::{LinkError, PlantEnd};
use transport::wire::{CommandMsg, SampleMsg, AXES};

/// Which way a link fault acts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Direction {
    /// Plant -> controller.
    Sample,
    /// Controller -> plant.
    Command,
    Both,
}

impl Direction {
    fn samples(self) -> bool {
        matches!(self, Direction::Sample | Direction::Both)
    }
    fn commands(self) -> bool {
        matches!(self, Direction::Command | Direction::Both)
    }
}

/// One fault, with its parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Fault {
    /// Each message in `direction` is dropped with `probability`.
    LinkDrop {
        direction: Direction,
        probability: f64,
    },
    /// Every message both ways is lost for the whole duration (a burst of loss).
    LinkBurstLoss {},
    /// Each command reaches the plant `delay_us` late.
    LinkDelay { delay_us: f64 },
    /// Each sample is sent twice with `probability`.
    LinkDuplicate { probability: f64 },
    /// With `probability` a sample is held back and sent after the next one.
    LinkReorder { probability: f64 },
    /// With `probability` one random bit of a message in `direction` is flipped after it was
    /// sealed: the receiver's CRC check must drop every one.
    LinkCorrupt {
        direction: Direction,
        probability: f64,
    },
    /// The encoder repeats the reading it had when the fault started.
    EncoderStuck { axis: Axis },
    /// The encoder reading jumps by `counts` (and stays offset for the duration).
    EncoderJump { axis: Axis, counts: i64 },
    /// The gyro's bias steps by `bias_dps`.
    GyroBiasStep { axis: Axis, bias_dps: f64 },
    /// The gyro reads 0.
    GyroDropout { axis: Axis },
    /// Extra white noise: `gyro_noise_dps` (1 sigma) on the rate, `encoder_noise_counts`
    /// (1 sigma, rounded) on the encoder.
    NoiseBurst {
        axis: Axis,
        gyro_noise_dps: f64,
        #[serde(default)]
        encoder_noise_counts: f64,
    },
    /// The drive delivers `1 - fraction` of the demand (a weakened drive).
    TorqueLoss { axis: Axis, fraction: f64 },
    /// The drive's demand saturates at `+/- u_max` (below its configured limit).
    SaturationDrop { axis: Axis, u_max: f64 },
    /// The payload's inertia is multiplied by `factor`.
    InertiaStep { axis: Axis, factor: f64 },
    /// Friction (Coulomb, static, viscous) is multiplied by `factor`.
    FrictionIncrease { axis: Axis, factor: f64 },
    /// An external torque `torque_nm` on the axis (physical model only).
    TorquePulse { axis: Axis, torque_nm: f64 },
    /// The controller process is stopped (`SIGSTOP`) for the duration, then continued.
    ControllerHang {},
    /// The controller process is killed (`SIGKILL`); with `restart` a new one is started at the
    /// end of the duration and must re-synchronise with the running plant.
    ControllerCrash { restart: bool },
    /// Error frames on the CAN bus, `per_second` of them (CAN links only).
    CanErrorFrames { per_second: f64 },
    /// The CAN interface is taken down for the duration (a bus-off), then up again (CAN only).
    CanBusOff {},
}

impl Fault {
    /// The `kind` name in reports: the variant's name in the scenario (`link_drop`, ...).
    pub fn kind(&self) -> &'static str {
        match self {
            Fault::LinkDrop { .. } => "link_drop",
            Fault::LinkBurstLoss {} => "link_burst_loss",
            Fault::LinkDelay { .. } => "link_delay",
            Fault::LinkDuplicate { .. } => "link_duplicate",
            Fault::LinkReorder { .. } => "link_reorder",
            Fault::LinkCorrupt { .. } => "link_corrupt",
            Fault::EncoderStuck { .. } => "encoder_stuck",
            Fault::EncoderJump { .. } => "encoder_jump",
            Fault::GyroBiasStep { .. } => "gyro_bias_step",
            Fault::GyroDropout { .. } => "gyro_dropout",
            Fault::NoiseBurst { .. } => "noise_burst",
            Fault::TorqueLoss { .. } => "torque_loss",
            Fault::SaturationDrop { .. } => "saturation_drop",
            Fault::InertiaStep { .. } => "inertia_step",
            Fault::FrictionIncrease { .. } => "friction_increase",
            Fault::TorquePulse { .. } => "torque_pulse",
            Fault::ControllerHang {} => "controller_hang",
            Fault::ControllerCrash { .. } => "controller_crash",
            Fault::CanErrorFrames { .. } => "can_error_frames",
            Fault::CanBusOff {} => "can_bus_off",
        }
    }

    /// The class: `link`, `sensor`, `actuator`, `plant`, `process` or `can`.
    pub fn class(&self) -> &'static str {
        match self {
            Fault::LinkDrop { .. }
            | Fault::LinkBurstLoss {}
            | Fault::LinkDelay { .. }
            | Fault::LinkDuplicate { .. }
            | Fault::LinkReorder { .. }
            | Fault::LinkCorrupt { .. } => "link",
            Fault::EncoderStuck { .. }
            | Fault::EncoderJump { .. }
            | Fault::GyroBiasStep { .. }
            | Fault::GyroDropout { .. }
            | Fault::NoiseBurst { .. } => "sensor",
            Fault::TorqueLoss { .. } | Fault::SaturationDrop { .. } => "actuator",
            Fault::InertiaStep { .. }
            | Fault::FrictionIncrease { .. }
            | Fault::TorquePulse { .. } => "plant",
            Fault::ControllerHang {} | Fault::ControllerCrash { .. } => "process",
            Fault::CanErrorFrames { .. } | Fault::CanBusOff {} => "can",
        }
    }

    /// Applied by [`FaultyPlantEnd`].
    pub fn is_link(&self) -> bool {
        self.class() == "link"
    }
    /// Applied by [`PlantFaults`].
    pub fn is_plant(&self) -> bool {
        matches!(self.class(), "sensor" | "actuator" | "plant")
    }
    /// Applied by the orchestrator to the controller process.
    pub fn is_process(&self) -> bool {
        self.class() == "process"
    }
    /// Applied by the orchestrator to the CAN bus.
    pub fn is_can(&self) -> bool {
        self.class() == "can"
    }

    /// The axis it acts on, if any.
    pub fn axis(&self) -> Option<Axis> {
        match *self {
            Fault::EncoderStuck { axis }
            | Fault::EncoderJump { axis, .. }
            | Fault::GyroBiasStep { axis, .. }
            | Fault::GyroDropout { axis }
            | Fault::NoiseBurst { axis, .. }
            | Fault::TorqueLoss { axis, .. }
            | Fault::SaturationDrop { axis, .. }
            | Fault::InertiaStep { axis, .. }
            | Fault::FrictionIncrease { axis, .. }
            | Fault::TorquePulse { axis, .. } => Some(axis),
            _ => None,
        }
    }

    /// Whether the plant's watchdog is expected to put it in its safe state during this fault
    /// (the controller stops answering).
    pub fn expects_safe_state(&self) -> bool {
        matches!(
            self,
            Fault::ControllerHang {} | Fault::ControllerCrash { .. } | Fault::CanBusOff {}
        ) || matches!(self, Fault::LinkBurstLoss {})
    }
}

/// One scheduled fault.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct FaultEntry {
    /// Plant time the fault starts, s.
    pub start_s: f64,
    /// How long it lasts, s.
    pub duration_s: f64,
    /// Time after the fault's end within which the loop must be back within its tracking
    /// bounds (and out of the safe state), s; the scenario's `fault_recovery_s` when absent.
    #[serde(default)]
    pub recovery_s: Option<f64>,
    /// A name for reports; the kind when absent.
    #[serde(default)]
    pub label: Option<String>,
    pub fault: Fault,
}

impl FaultEntry {
    /// The fault is active at plant time `t_s`: `start <= t < start + duration`.
    #[inline]
    pub fn active(&self, t_s: f64) -> bool {
        t_s >= self.start_s && t_s < self.start_s + self.duration_s
    }

    /// End time, s.
    pub fn end_s(&self) -> f64 {
        self.start_s + self.duration_s
    }

    /// The label, or the kind.
    pub fn name(&self) -> String {
        self.label
            .clone()
            .unwrap_or_else(|| self.fault.kind().to_string())
    }
}

/// A fault entry the harness cannot run.
#[derive(Debug, Error, PartialEq)]
#[error("faults[{index}].{field}: expected {expected}, got {value}")]
pub struct FaultError {
    pub index: usize,
    /// The field's path inside the entry, e.g. `fault.link_drop.probability`.
    pub field: String,
    pub expected: &'static str,
    pub value: String,
}

/// Most faults a run may have (one bit each in the plant's records).
pub const MAX_FAULTS: usize = 32;

/// Checks every entry: times within the run, parameters in range.
pub fn validate(entries: &[FaultEntry], duration_s: f64) -> Result<(), FaultError> {
    if entries.len() > MAX_FAULTS {
        return Err(FaultError {
            index: MAX_FAULTS,
            field: String::new(),
            expected: "at most 32 faults per scenario",
            value: entries.len().to_string(),
        });
    }
    for (index, e) in entries.iter().enumerate() {
        validate_times(index, e, duration_s)?;
        validate_params(index, e)?;
    }
    Ok(())
}

/// The error of entry `index`: its `field` is not `expected`, it is `value`.
fn entry_error(index: usize, field: &str, expected: &'static str, value: f64) -> FaultError {
    FaultError {
        index,
        field: field.to_string(),
        expected,
        value: value.to_string(),
    }
}

/// Entry `index`'s times: it starts within the run, lasts > 0 s, and its recovery time, when
/// given, is >= 0 s.
fn validate_times(index: usize, e: &FaultEntry, duration_s: f64) -> Result<(), FaultError> {
    let err = |field: &str, expected: &'static str, value: f64| {
        entry_error(index, field, expected, value)
    };
    if !(e.start_s.is_finite() && e.start_s >= 0.0 && e.start_s < duration_s) {
        return Err(err("start_s", "a time >= 0 within the run", e.start_s));
    }
    if !(e.duration_s.is_finite() && e.duration_s > 0.0) {
        return Err(err("duration_s", "a duration > 0 s", e.duration_s));
    }
    if let Some(r) = e.recovery_s {
        if !(r.is_finite() && r >= 0.0) {
            return Err(err("recovery_s", "a time >= 0 s", r));
        }
    }
    Ok(())
}

/// Entry `index`'s fault parameters, each in its range (`fault.<kind>.<name>`):
/// probabilities in [0, 1], delays, factors and rates finite and positive or non-negative,
/// biases and torques finite.
fn validate_params(index: usize, e: &FaultEntry) -> Result<(), FaultError> {
    let kind = e.fault.kind();
    let f = |name: &str| format!("fault.{kind}.{name}");
    let err = |name: &str, expected: &'static str, value: f64| {
        entry_error(index, &f(name), expected, value)
    };
    let prob = |name: &str, p: f64| {
        if (0.0..=1.0).contains(&p) {
            Ok(())
        } else {
            Err(err(name, "a probability in [0, 1]", p))
        }
    };
    let positive = |name: &str, v: f64| {
        if v.is_finite() && v > 0.0 {
            Ok(())
        } else {
            Err(err(name, "a finite number > 0", v))
        }
    };
    let non_negative = |name: &str, v: f64| {
        if v.is_finite() && v >= 0.0 {
            Ok(())
        } else {
            Err(err(name, "a finite number >= 0", v))
        }
    };
    match &e.fault {
        Fault::LinkDrop { probability, .. }
        | Fault::LinkDuplicate { probability }
        | Fault::LinkReorder { probability }
        | Fault::LinkCorrupt { probability, .. } => prob("probability", *probability)?,
        Fault::LinkDelay { delay_us } => positive("delay_us", *delay_us)?,
        Fault::GyroBiasStep { bias_dps, .. } => {
            if !bias_dps.is_finite() {
                return Err(err("bias_dps", "a finite number", *bias_dps));
            }
        }
        Fault::NoiseBurst {
            gyro_noise_dps,
            encoder_noise_counts,
            ..
        } => {
            non_negative("gyro_noise_dps", *gyro_noise_dps)?;
            non_negative("encoder_noise_counts", *encoder_noise_counts)?;
        }
        Fault::TorqueLoss { fraction, .. } => {
            if !(0.0..=1.0).contains(fraction) {
                return Err(err("fraction", "a fraction in [0, 1]", *fraction));
            }
        }
        Fault::SaturationDrop { u_max, .. } => non_negative("u_max", *u_max)?,
        Fault::InertiaStep { factor, .. } => positive("factor", *factor)?,
        Fault::FrictionIncrease { factor, .. } => non_negative("factor", *factor)?,
        Fault::TorquePulse { torque_nm, .. } => {
            if !torque_nm.is_finite() {
                return Err(err("torque_nm", "a finite torque", *torque_nm));
            }
        }
        Fault::CanErrorFrames { per_second } => positive("per_second", *per_second)?,
        Fault::EncoderStuck { .. }
        | Fault::EncoderJump { .. }
        | Fault::GyroDropout { .. }
        | Fault::LinkBurstLoss {}
        | Fault::ControllerHang {}
        | Fault::ControllerCrash { .. }
        | Fault::CanBusOff {} => {}
    }
    Ok(())
}

/// Bit i set when fault i is active at `t_s`.
#[inline]
pub fn active_mask(entries: &[FaultEntry], t_s: f64) -> u32 {
    let mut m = 0;
    for (i, e) in entries.iter().enumerate().take(MAX_FAULTS) {
        if e.active(t_s) {
            m |= 1 << i;
        }
    }
    m
}

fn stream(seed: u64, index: usize) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    // Streams 0..24 are the plant's (8 per axis); the faults' start at 64.
    rng.set_stream(64 + index as u64);
    rng
}

/// A standard normal draw: the plant's Box-Muller ([`plant_emulator::standard_normal`]).
fn normal(rng: &mut ChaCha8Rng) -> f64 {
    plant_emulator::standard_normal(rng)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn entry(start_s: f64, duration_s: f64, fault: Fault) -> FaultEntry {
        FaultEntry {
            start_s,
            duration_s,
            recovery_s: None,
            label: None,
            fault,
        }
    }

    #[test]
    fn validation_names_the_entry_and_the_field() {
        let e = vec![
            entry(1.0, 1.0, Fault::ControllerHang {}),
            entry(
                2.0,
                1.0,
                Fault::LinkDrop {
                    direction: Direction::Both,
                    probability: 1.5,
                },
            ),
        ];
        let err = validate(&e, 10.0).unwrap_err();
        assert_eq!(err.index, 1);
        assert_eq!(err.field, "fault.link_drop.probability");
        assert!(err
            .to_string()
            .contains("faults[1].fault.link_drop.probability"));
        let late = vec![entry(12.0, 1.0, Fault::ControllerHang {})];
        assert_eq!(validate(&late, 10.0).unwrap_err().field, "start_s");
    }

    #[test]
    fn scenario_json_round_trips() {
        let text = r#"{"start_s": 5, "duration_s": 0.5, "fault": {"encoder_jump": {"axis": "R", "counts": 40}}}"#;
        let e: FaultEntry = serde_json::from_str(text).unwrap();
        assert_eq!(
            e.fault,
            Fault::EncoderJump {
                axis: Axis::R,
                counts: 40
            }
        );
        let bad = r#"{"start_s": 5, "duration_s": 0.5, "fault": {"encoder_jump": {"axis": "R", "count": 40}}}"#;
        assert!(serde_json::from_str::<FaultEntry>(bad).is_err());
    }

    #[test]
    fn active_mask_sets_the_bits_of_active_faults() {
        let e = vec![
            entry(1.0, 1.0, Fault::ControllerHang {}),
            entry(1.5, 1.0, Fault::LinkBurstLoss {}),
        ];
        assert_eq!(active_mask(&e, 0.5), 0);
        assert_eq!(active_mask(&e, 1.2), 0b01);
        assert_eq!(active_mask(&e, 1.7), 0b11);
        assert_eq!(active_mask(&e, 2.0), 0b10);
        assert_eq!(active_mask(&e, 2.5), 0);
    }

    fn sample_with(counts: i64, lsb: i64) -> PlantSample {
        let mut s = PlantSample::default();
        s.axes[0] = Some(plant_emulator::AxisSample {
            encoder_counts: counts,
            measured_angle_rad: counts as f64 * 1e-4,
            gyro_lsb: lsb,
            measured_rate_rad_s: lsb as f64 * 1e-3,
            ..Default::default()
        });
        s
    }

    #[test]
    fn sensor_faults_change_the_readings_only_while_active() {
        let e = vec![
            entry(1.0, 1.0, Fault::EncoderStuck { axis: Axis::A }),
            entry(
                3.0,
                1.0,
                Fault::EncoderJump {
                    axis: Axis::A,
                    counts: 50,
                },
            ),
            entry(
                5.0,
                1.0,
                Fault::GyroBiasStep {
                    axis: Axis::A,
                    bias_dps: 1.0_f64.to_degrees() * 0.01,
                },
            ),
            entry(7.0, 1.0, Fault::GyroDropout { axis: Axis::A }),
        ];
        let mut f = PlantFaults::new(&e, 0, [1e-4, 0.0, 0.0], [1e-3, 0.0, 0.0]);
        let mut s = sample_with(10, 20);
        f.on_sample(0.5, &mut s);
        assert_eq!(s, sample_with(10, 20));
        let mut s = sample_with(10, 20);
        f.on_sample(1.0, &mut s);
        let mut s2 = sample_with(99, 20);
        f.on_sample(1.5, &mut s2);
        assert_eq!(
            s2.axes[0].unwrap().encoder_counts,
            10,
            "stuck at the first reading"
        );
        let mut s3 = sample_with(99, 20);
        f.on_sample(2.5, &mut s3);
        assert_eq!(s3.axes[0].unwrap().encoder_counts, 99, "released");
        let mut s4 = sample_with(99, 20);
        f.on_sample(3.5, &mut s4);
        let a = s4.axes[0].unwrap();
        assert_eq!(a.encoder_counts, 149);
        assert_eq!(a.measured_angle_rad, 149.0 * 1e-4);
        let mut s5 = sample_with(0, 20);
        f.on_sample(5.5, &mut s5);
        assert_eq!(s5.axes[0].unwrap().gyro_lsb, 30, "0.01 rad/s = 10 LSB more");
        let mut s6 = sample_with(0, 20);
        f.on_sample(7.5, &mut s6);
        assert_eq!(s6.axes[0].unwrap().measured_rate_rad_s, 0.0);
    }

    #[test]
    fn actuator_faults_shape_the_demand() {
        let e = vec![
            entry(
                1.0,
                1.0,
                Fault::TorqueLoss {
                    axis: Axis::R,
                    fraction: 0.25,
                },
            ),
            entry(
                1.5,
                1.0,
                Fault::SaturationDrop {
                    axis: Axis::P,
                    u_max: 2.0,
                },
            ),
        ];
        let f = PlantFaults::new(&e, 0, [0.0; 3], [0.0; 3]);
        assert_eq!(f.on_command(0.0, [4.0, 4.0, -4.0]), [4.0, 4.0, -4.0]);
        assert_eq!(f.on_command(1.7, [4.0, 4.0, -4.0]), [4.0, 3.0, -2.0]);
    }

    #[test]
    fn plant_modifiers_change_only_at_fault_edges() {
        let e = vec![entry(
            1.0,
            1.0,
            Fault::InertiaStep {
                axis: Axis::P,
                factor: 1.5,
            },
        )];
        let mut f = PlantFaults::new(&e, 0, [0.0; 3], [0.0; 3]);
        assert_eq!(f.modifiers(0.0), None);
        let m = f.modifiers(1.0).expect("changes at the start");
        assert_eq!(m[2].inertia_scale, 1.5);
        assert_eq!(f.modifiers(1.5), None);
        assert_eq!(f.modifiers(2.0), Some([AxisModifiers::default(); 3]));
    }

    /// A test double for the transport: an in-memory queue of commands (the real ones are
    /// exercised by the soak tests; this checks the counting alone).
    #[derive(Default)]
    struct QueuedCommandsDouble {
        commands: std::collections::VecDeque<CommandMsg>,
    }

    impl PlantEnd for QueuedCommandsDouble {
        fn send_sample(&mut self, _: &SampleMsg) -> Result<(), LinkError> {
            Ok(())
        }
        fn recv_command(&mut self, _: u64) -> Result<Option<CommandMsg>, LinkError> {
            Ok(self.commands.pop_front())
        }
    }

    #[test]
    fn link_events_count_every_message_not_one_per_period() {
        let corrupt_all = entry(
            0.0,
            10.0,
            Fault::LinkCorrupt {
                direction: Direction::Both,
                probability: 1.0,
            },
        );
        let inner = QueuedCommandsDouble {
            commands: (0..3).map(|_| CommandMsg::default()).collect(),
        };
        let mut end = FaultyPlantEnd::new(inner, &[corrupt_all], 7);
        end.send_sample(&SampleMsg::default()).unwrap();
        // Three commands arrive within one period (a late one and the catch-up), all corrupted.
        for _ in 0..3 {
            assert!(end.recv_command(0).unwrap().is_some());
        }
        let counts = end.take_events();
        let n = |bit: u64| link_events::count(0, counts, bit.trailing_zeros() as usize);
        assert_eq!(n(link_events::SAMPLE_CORRUPTED), 1);
        assert_eq!(n(link_events::COMMAND_CORRUPTED), 3);
        assert_eq!(n(link_events::COMMAND_DROPPED), 0);
        assert_eq!(
            link_events::bits_of(counts),
            link_events::SAMPLE_CORRUPTED | link_events::COMMAND_CORRUPTED
        );
        assert_eq!(end.take_events(), 0, "taking the events clears them");
        // A trace from before the counts: one event per bit set.
        assert_eq!(link_events::count(link_events::COMMAND_CORRUPTED, 0, 5), 1);
    }
}
