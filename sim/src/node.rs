//! The two ends of the link around the pure cores: the plant node turns plant samples into
//! wire samples and wire commands into plant inputs; the controller node turns wire samples
//! into wire commands through the control laws. The lockstep runner connects them directly;
//! the real-time processes connect them through a link. Both use exactly this code, so the
//! wire format is exercised in every run.

use controller::{Law, LawInput, LawOutput, LawParams, NominalModel, RefSample, Reference};
use faults::PlantFaults;
use plant_emulator::{Plant, PlantSample};
use transport::{AxisFeedback, CommandMsg, SampleMsg, AXES};

/// The plant side, with the plan's plant, sensor and actuator faults around it.
#[derive(Debug, Clone)]
pub struct PlantNode {
    plant: Plant,
    faults: Option<PlantFaults>,
    /// Bits of the faults active at the last sample.
    faults_active: u32,
    fault_entries: Vec<faults::FaultEntry>,
    /// The loop's command delay a lockstep run models (none by default).
    delay: CommandDelayLine,
}

/// The loop's command delay in whole periods, as a lockstep run models it: what goes in at
/// period k comes out at period k + n, zeros before (`u_out(k) = u_in(k - n)`, 0 for k < n).
/// The ring is reserved when it is made: pushing never allocates.
#[derive(Debug, Clone, Default)]
pub struct CommandDelayLine {
    ring: Vec<[f64; AXES]>,
    next: usize,
}

impl CommandDelayLine {
    /// A delay of `periods` periods (0: every command out as it goes in).
    pub fn new(periods: u64) -> Self {
        Self {
            ring: vec![[0.0; AXES]; periods as usize],
            next: 0,
        }
    }

    /// The delay, periods.
    pub fn periods(&self) -> u64 {
        self.ring.len() as u64
    }

    /// Puts this period's command in and returns the one of `n` periods ago.
    pub fn push(&mut self, u: [f64; AXES]) -> [f64; AXES] {
        let Some(slot) = self.ring.get_mut(self.next) else {
            return u;
        };
        let out = std::mem::replace(slot, u);
        self.next = (self.next + 1) % self.ring.len();
        out
    }
}

/// The sensors' resolutions per axis (rad per count, rad/s per LSB; 0 = sensor off).
fn resolutions(plan: &scenarios::plan::RunPlan) -> ([f64; AXES], [f64; AXES]) {
    let mut q = ([0.0; AXES], [0.0; AXES]);
    for (i, a) in plan.plant.axes.iter().enumerate() {
        if let Some(a) = a {
            if a.sensors.encoder.enabled {
                q.0[i] = a.sensors.encoder.resolution_deg.to_radians();
            }
            if a.sensors.gyro.enabled {
                q.1[i] = a.sensors.gyro.resolution_dps.to_radians();
            }
        }
    }
    q
}

impl PlantNode {
    /// A plant with no faults.
    pub fn new(plant: Plant) -> Self {
        Self {
            plant,
            faults: None,
            faults_active: 0,
            fault_entries: Vec::new(),
            delay: CommandDelayLine::default(),
        }
    }

    /// The plan's plant with the plan's faults.
    pub fn of_plan(plan: &scenarios::plan::RunPlan) -> Result<Self, plant_emulator::PlantError> {
        let plant = Plant::new(&plan.plant, plan.seed)?;
        let (qe, qg) = resolutions(plan);
        let f = PlantFaults::new(&plan.faults, plan.seed, qe, qg);
        Ok(Self {
            plant,
            faults: (!f.is_empty()).then_some(f),
            faults_active: 0,
            fault_entries: plan.faults.clone(),
            delay: CommandDelayLine::default(),
        })
    }

    /// The plant holding each command `periods` periods after the sample it was computed from
    /// (the lockstep model of the loop's delay; a real-time loop has its own).
    pub fn with_command_delay(mut self, periods: u64) -> Self {
        self.delay = CommandDelayLine::new(periods);
        self
    }

    /// Bit i set when the plan's fault i was active at the last sample.
    pub fn faults_active(&self) -> u32 {
        self.faults_active
    }

    fn t_s(&self) -> f64 {
        (self.plant.k() * self.plant.period_ns()) as f64 * 1e-9
    }

    /// Measures the plant at `t_k` (through the sensor faults) and packs the wire sample.
    pub fn sample(&mut self) -> (SampleMsg, PlantSample) {
        let t_s = self.t_s();
        if !self.fault_entries.is_empty() {
            self.faults_active = faults::active_mask(&self.fault_entries, t_s);
        }
        if let Some(f) = self.faults.as_mut() {
            if let Some(m) = f.modifiers(t_s) {
                for ax in plant_emulator::Axis::ALL {
                    self.plant.set_modifiers(ax, m[ax.index()]);
                }
            }
        }
        let mut ps = self.plant.measure();
        if let Some(f) = self.faults.as_mut() {
            f.on_sample(t_s, &mut ps);
        }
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
        let _ = self.apply_u(cmd.u());
    }

    /// Holds `u` (per axis) over the next period: a held command, or zeros in the safe state;
    /// through the command delay line (if any) and the actuator faults. Returns what the
    /// drives were given: `u` after the delay and the faults.
    pub fn apply_u(&mut self, u: [f64; AXES]) -> [f64; AXES] {
        let u = self.delay.push(u);
        let u = match &self.faults {
            Some(f) => f.on_command(self.t_s(), u),
            None => u,
        };
        self.plant.step(u);
        u
    }
}

/// The law of one axis: a built-in one, or a controller build loaded as a C-ABI library.
#[derive(Debug)]
pub enum AxisLaw {
    Builtin(Law),
    External(controller_ffi::ExternalAxis),
}

impl AxisLaw {
    /// One sample `k` at `t_s`: `u_k = law(theta_m, theta'_m, theta_d(t_k))`. A build's step
    /// can fail (an error code, a non-finite command); a built-in law's cannot.
    #[inline]
    pub fn step(
        &mut self,
        k: u64,
        t_s: f64,
        input: &LawInput,
    ) -> Result<LawOutput, controller_ffi::FfiError> {
        match self {
            AxisLaw::Builtin(law) => Ok(law.step(input)),
            AxisLaw::External(x) => x.step(k, t_s, input),
        }
    }
}

/// One axis of the controller: its law and its reference.
#[derive(Debug)]
pub struct AxisLoop {
    pub law: AxisLaw,
    pub reference: Reference,
}

/// What the controller computed for one axis at one sample, for logs.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AxisStep {
    pub reference: RefSample,
    pub output: LawOutput,
}

/// The real-time contract of a controller build, measured over a run: the time of each
/// period's steps against the deadline, and the C allocations made inside them.
#[derive(Debug)]
struct BuildMonitor {
    times: controller_ffi::StepTimes,
    /// [`controller_ffi::step_alloc::step_allocations`] when the run started.
    allocations_at_start: u64,
}

/// What a controller build did over a run ([`ControllerNode::build_run`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BuildRun {
    /// The time of each period's steps (all axes), against the deadline.
    pub times: controller_ffi::StepTimeSummary,
    /// C allocations inside the steps; `None` when this process does not count them (it
    /// does not interpose the C allocator: see `controller_ffi::step_alloc`).
    pub step_allocations: Option<u64>,
}

/// The controller side.
#[derive(Debug)]
pub struct ControllerNode {
    axes: [Option<AxisLoop>; AXES],
    /// Set when the laws are a controller build.
    build: Option<BuildMonitor>,
}

impl ControllerNode {
    /// `laws[i] = Some((params, nominal, reference))` for each controlled axis: the
    /// built-in laws.
    pub fn new(laws: [Option<(LawParams, NominalModel, Reference)>; AXES], period_s: f64) -> Self {
        Self {
            axes: laws.map(|l| {
                l.map(|(p, n, r)| AxisLoop {
                    law: AxisLaw::Builtin(Law::new(p, n, period_s)),
                    reference: r,
                })
            }),
            build: None,
        }
    }

    /// The controller of a run, for `hil sim` and the controller process alike: the plan's
    /// built-in laws, or (`build`) the controller build on every controlled axis, each
    /// axis's state given the plan's `build_params` and its [`controller_ffi::AxisConfig`]
    /// (the nominal model and period the built-in law would get, the deadline
    /// `deadline_ns` after the sample, the run's sample count).
    pub fn of_plan(
        plan: &scenarios::plan::RunPlan,
        build: Option<&controller_ffi::ExternalLibrary>,
        deadline_ns: u64,
    ) -> Result<Self, controller_ffi::FfiError> {
        let period_s = plan.plant.period_ns as f64 * 1e-9;
        let Some(library) = build else {
            return Ok(Self::new(plan.laws.clone(), period_s));
        };
        // A stop of the process by a signal (the controller_hang fault) is not the build's
        // block: counted, so that its step is told apart.
        if let Err(e) = controller_ffi::count_continues() {
            eprintln!("warning: cannot count SIGCONTs ({e}): a step the process was stopped in would count as blocked");
        }
        let mut axes: [Option<AxisLoop>; AXES] = [None, None, None];
        for (i, l) in plan.laws.iter().enumerate() {
            if let Some((_, nominal, r)) = l {
                let cfg = controller_ffi::AxisConfig {
                    axis: i as u32,
                    period_s,
                    nominal: *nominal,
                    deadline_s: deadline_ns as f64 * 1e-9,
                    sample_count: plan.sample_count(),
                };
                axes[i] = Some(AxisLoop {
                    law: AxisLaw::External(library.init_axis(&cfg, &plan.build_params[i])?),
                    reference: r.clone(),
                });
            }
        }
        Ok(Self {
            axes,
            build: Some(BuildMonitor {
                times: controller_ffi::StepTimes::new(deadline_ns),
                allocations_at_start: controller_ffi::step_alloc::step_allocations(),
            }),
        })
    }

    /// The build's contract so far; `None` for the built-in laws.
    pub fn build_run(&self) -> Option<BuildRun> {
        self.build.as_ref().map(|b| BuildRun {
            times: b.times.summary(),
            step_allocations: controller_ffi::step_alloc::interposed()
                .then(|| controller_ffi::step_alloc::step_allocations() - b.allocations_at_start),
        })
    }

    /// Runs every axis's law on the sample: `u_k = law(theta_m, theta'_m, theta_d(t_k))`.
    /// Axes without a law, or absent from the sample, get `u = 0`. A controller build that
    /// fails a step (an error code, a non-finite command) is an error; its steps are timed
    /// together, one time per period (the deadline is the command's): the thread's CPU time,
    /// judged, the wall time, and whether the thread blocked in them (its voluntary context
    /// switches, judged; see `controller_ffi::StepTimes`).
    pub fn step(
        &mut self,
        sample: &SampleMsg,
    ) -> Result<(CommandMsg, [Option<AxisStep>; AXES]), controller_ffi::FfiError> {
        let started = self.build.is_some().then(|| {
            (
                controller_ffi::BlockCounters::now(),
                controller_ffi::thread_cpu_ns(),
                std::time::Instant::now(),
            )
        });
        let r = self.step_axes(sample);
        if let (Some(b), Some((block0, cpu0, wall0))) = (self.build.as_mut(), started) {
            let wall_ns = wall0.elapsed().as_nanos() as u64;
            let cpu_ns = controller_ffi::thread_cpu_ns().saturating_sub(cpu0);
            let blocked = controller_ffi::BlockCounters::now()
                .zip(block0)
                .is_some_and(|(c1, c0)| c0.blocked_until(&c1));
            b.times.record_step(cpu_ns, wall_ns, blocked);
        }
        r
    }

    fn step_axes(
        &mut self,
        sample: &SampleMsg,
    ) -> Result<(CommandMsg, [Option<AxisStep>; AXES]), controller_ffi::FfiError> {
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
                let input = LawInput {
                    angle_rad: fb.angle_rad,
                    rate_rad_s: fb.rate_rad_s,
                    reference,
                };
                let output = ax.law.step(sample.seq, t_s, &input)?;
                out.u = output.u;
                *step = Some(AxisStep { reference, output });
            }
        }
        Ok((cmd, steps))
    }
}

/// The plant's truth of every axis, for the bridge.
pub fn truth_axes(ps: &PlantSample) -> [transport::wire::AxisTruth; AXES] {
    ps.axes.map(transport::wire::AxisTruth::of)
}

/// The controller's terms of every axis, for the bridge.
pub fn telemetry_of(seq: u64, steps: &[Option<AxisStep>; AXES]) -> transport::wire::TelemetryMsg {
    let mut t = transport::wire::TelemetryMsg {
        seq,
        ..Default::default()
    };
    for (out, step) in t.axes.iter_mut().zip(steps) {
        if let Some(s) = step {
            *out = transport::wire::AxisTelemetry {
                reference: s.reference,
                u: s.output.u,
                terms: s.output.terms,
                present: 1,
            };
        }
    }
    t
}

/// The inverse of [`telemetry_of`] for one axis (an absent axis gives the default step).
pub fn axis_step_of(t: &transport::wire::AxisTelemetry) -> AxisStep {
    if t.present != 1 {
        return AxisStep::default();
    }
    AxisStep {
        reference: t.reference,
        output: LawOutput {
            u: t.u,
            terms: t.terms,
        },
    }
}
