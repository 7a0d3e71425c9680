//! The two ends of the link around the pure cores: the plant node turns plant samples into
//! wire samples and wire commands into plant inputs; the controller node turns wire samples
//! into wire commands through the control laws. The lockstep runner connects them directly;
//! the real-time processes connect them through a link. Both use exactly this code, so the
//! wire format is exercised in every run.

use bridge::{AxisFeedback, CommandMsg, SampleMsg, AXES};
use controller::{Law, LawInput, LawOutput, LawParams, NominalModel, RefSample, Reference};
use plant_emulator::{Plant, PlantSample};

/// The plant side.
#[derive(Debug, Clone)]
pub struct PlantNode {
    plant: Plant,
}

impl PlantNode {
    pub fn new(plant: Plant) -> Self {
        Self { plant }
    }

    /// Measures the plant at `t_k` and packs the wire sample.
    pub fn sample(&mut self) -> (SampleMsg, PlantSample) {
        let ps = self.plant.measure();
        let mut msg = SampleMsg {
            seq: ps.k,
            plant_time_ns: ps.t_ns,
            ..SampleMsg::default()
        };
        for (fb, ax) in msg.axes.iter_mut().zip(ps.axes.iter()) {
            if let Some(a) = ax {
                *fb = AxisFeedback {
                    angle_rad: a.measured_angle_rad,
                    rate_rad_s: a.measured_rate_rad_s,
                    encoder_counts: a.encoder_counts,
                    gyro_lsb: a.gyro_lsb,
                    status: a.status,
                    present: 1,
                };
            }
        }
        (msg, ps)
    }

    /// Holds the command's demands over the next period.
    pub fn apply(&mut self, cmd: &CommandMsg) {
        self.plant.step(cmd.u());
    }

    /// Holds `u` (per axis) over the next period: a held command, or zeros in the safe state.
    pub fn apply_u(&mut self, u: [f64; AXES]) {
        self.plant.step(u);
    }
}

/// One axis of the controller: its law and its reference.
#[derive(Debug, Clone)]
pub struct AxisLoop {
    pub law: Law,
    pub reference: Reference,
}

/// What the controller computed for one axis at one sample, for logs.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AxisStep {
    pub reference: RefSample,
    pub output: LawOutput,
}

/// The controller side.
#[derive(Debug, Clone)]
pub struct ControllerNode {
    axes: [Option<AxisLoop>; AXES],
}

impl ControllerNode {
    /// `laws[i] = Some((params, nominal, reference))` for each controlled axis.
    pub fn new(laws: [Option<(LawParams, NominalModel, Reference)>; AXES], period_s: f64) -> Self {
        Self {
            axes: laws.map(|l| {
                l.map(|(p, n, r)| AxisLoop {
                    law: Law::new(p, n, period_s),
                    reference: r,
                })
            }),
        }
    }

    /// Runs every axis's law on the sample: `u_k = law(theta_m, theta'_m, theta_d(t_k))`.
    /// Axes without a law, or absent from the sample, get `u = 0`.
    pub fn step(&mut self, sample: &SampleMsg) -> (CommandMsg, [Option<AxisStep>; AXES]) {
        let t_s = sample.plant_time_ns as f64 * 1e-9;
        let mut cmd = CommandMsg {
            seq: sample.seq,
            ..CommandMsg::default()
        };
        let mut steps = [None; AXES];
        for (((fb, ax), out), step) in sample
            .axes
            .iter()
            .zip(self.axes.iter_mut())
            .zip(cmd.axes.iter_mut())
            .zip(steps.iter_mut())
        {
            if let (Some(ax), 1) = (ax.as_mut(), fb.present) {
                let reference = ax.reference.eval(t_s);
                let output = ax.law.step(&LawInput {
                    angle_rad: fb.angle_rad,
                    rate_rad_s: fb.rate_rad_s,
                    reference,
                });
                out.u = output.u;
                *step = Some(AxisStep { reference, output });
            }
        }
        (cmd, steps)
    }
}

/// The plant's truth of every axis, for the bridge.
pub fn truth_axes(ps: &PlantSample) -> [bridge::wire::AxisTruth; AXES] {
    ps.axes.map(|a| match a {
        Some(a) => bridge::wire::AxisTruth {
            angle_rad: a.angle_rad,
            rate_rad_s: a.rate_rad_s,
            current_a: a.current_a,
            measured_angle_rad: a.measured_angle_rad,
            measured_rate_rad_s: a.measured_rate_rad_s,
            encoder_counts: a.encoder_counts,
            gyro_lsb: a.gyro_lsb,
            status: a.status,
            present: 1,
        },
        None => bridge::wire::AxisTruth::default(),
    })
}

/// The inverse of [`truth_axes`] for one axis: `None` for an absent axis.
pub fn axis_sample_of(t: &bridge::wire::AxisTruth) -> Option<plant_emulator::AxisSample> {
    (t.present == 1).then_some(plant_emulator::AxisSample {
        angle_rad: t.angle_rad,
        rate_rad_s: t.rate_rad_s,
        current_a: t.current_a,
        measured_angle_rad: t.measured_angle_rad,
        measured_rate_rad_s: t.measured_rate_rad_s,
        encoder_counts: t.encoder_counts,
        gyro_lsb: t.gyro_lsb,
        status: t.status,
    })
}

/// The controller's terms of every axis, for the bridge.
pub fn telemetry_of(seq: u64, steps: &[Option<AxisStep>; AXES]) -> bridge::wire::TelemetryMsg {
    let mut t = bridge::wire::TelemetryMsg {
        seq,
        ..Default::default()
    };
    for (out, step) in t.axes.iter_mut().zip(steps) {
        if let Some(s) = step {
            let x = &s.output.terms;
            *out = bridge::wire::AxisTelemetry {
                ref_rad: s.reference.pos_rad,
                ref_rad_s: s.reference.vel_rad_s,
                ref_rad_s2: s.reference.acc_rad_s2,
                u: s.output.u,
                e1_rad: x.e1_rad,
                e2_rad_s: x.e2_rad_s,
                s: x.s,
                kbar: x.kbar,
                d_bound: x.d_bound,
                d_hat: x.d_hat,
                u_eq: x.u_eq,
                u_sw: x.u_sw,
                integral: x.integral,
                present: 1,
            };
        }
    }
    t
}

/// The inverse of [`telemetry_of`] for one axis (an absent axis gives the default step).
pub fn axis_step_of(t: &bridge::wire::AxisTelemetry) -> AxisStep {
    if t.present != 1 {
        return AxisStep::default();
    }
    AxisStep {
        reference: RefSample {
            pos_rad: t.ref_rad,
            vel_rad_s: t.ref_rad_s,
            acc_rad_s2: t.ref_rad_s2,
        },
        output: LawOutput {
            u: t.u,
            terms: controller::LawTerms {
                e1_rad: t.e1_rad,
                e2_rad_s: t.e2_rad_s,
                s: t.s,
                kbar: t.kbar,
                d_bound: t.d_bound,
                d_hat: t.d_hat,
                u_eq: t.u_eq,
                u_sw: t.u_sw,
                integral: t.integral,
            },
        },
    }
}
