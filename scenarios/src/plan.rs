//! The plan of a scenario's runs: each run x seed resolved into everything needed to execute
//! it (the plant's configuration with the faults' torque pulses, each axis's law, nominal
//! model and reference), the same for `hil sim`, `hil run` and every process of a run.

use controller::{LawKind, LawParams, NominalModel, Reference};
use plant_emulator::{AxisPlantParams, PlantConfig, PlantModel};
use transport::AXES;

use crate::doc::{AxisScenario, RunSpec, Scenario};

/// Which runs of a scenario to execute.
#[derive(Debug, Clone, Default)]
pub struct RunFilter {
    /// Only these laws (all when empty).
    pub controllers: Vec<LawKind>,
    /// These seeds instead of the scenario's.
    pub seeds: Option<Vec<u64>>,
}

/// One run, fully resolved: everything needed to execute it.
#[derive(Debug, Clone)]
pub struct RunPlan {
    /// Index in the scenario's `runs`.
    pub run_index: usize,
    pub label: String,
    pub controller: LawKind,
    pub dj: f64,
    pub seed: u64,
    pub duration_s: f64,
    pub plant: PlantConfig,
    /// Per axis: the law's parameters, its nominal model and the reference.
    pub laws: [Option<(LawParams, NominalModel, Reference)>; AXES],
    /// Per axis: the parameters a controller build gets ([`build_params_of`]).
    pub build_params: [Vec<f64>; AXES],
    /// The scenario's faults (the `torque_pulse`s are already in `plant`'s disturbances).
    pub faults: Vec<faults::FaultEntry>,
    /// The loop's command delay a lockstep run models, periods (the scenario's
    /// `command_delay`; 0 when absent).
    pub command_delay_periods: u64,
    /// The plant's watchdog: consecutive periods without their command before the safe
    /// state ([`DEFAULT_SAFE_AFTER_MISSES`], `hil run --safe-after-misses`'s default; `hil sim
    /// --safe-after-misses`). A lockstep run misses commands only where a loss fault drops
    /// them.
    pub safe_after_misses: u64,
    /// The plant leaves its safe state after this many on-time commands (the scenario's
    /// `soak.rearm_after_commands`); latched when `None`.
    pub rearm_after_commands: Option<u64>,
}

/// The plant's watchdog default, periods: 20 ms at 1 ms (`hil run --safe-after-misses`).
pub const DEFAULT_SAFE_AFTER_MISSES: u64 = 20;

impl RunPlan {
    /// Which axes the plant simulates, in wire order.
    pub fn present_axes(&self) -> [bool; AXES] {
        [0, 1, 2].map(|i| self.plant.axes[i].is_some())
    }

    /// Number of samples recorded: k = 0 ..= N with `N = round(T / Ts)`.
    pub fn sample_count(&self) -> u64 {
        (self.duration_s * 1e9 / self.plant.period_ns as f64).round() as u64 + 1
    }
}

/// A plan that cannot be made.
#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    #[error("no run of the scenario matches --controller {wanted}; it has: {available}")]
    NoRun { wanted: String, available: String },
}

/// The nominal model of an axis: the scenario's, or the reference plant's own (A0, B0).
pub fn nominal_of(axis: &AxisScenario) -> Option<NominalModel> {
    axis.nominal.or(match &axis.plant.dynamics {
        PlantModel::Reference(r) => Some(NominalModel {
            a0_per_s: r.a0_per_s,
            b0_rad_s2_per_u: r.b0_rad_s2_per_u,
        }),
        PlantModel::Physical(_) => None,
    })
}

/// The parameters of `kind` on an axis: the explicit set if given, else the preset's.
pub fn law_params_of(axis: &AxisScenario, kind: LawKind) -> LawParams {
    let g = &axis.gains;
    let explicit = match kind {
        LawKind::Pid => g.pid.map(LawParams::Pid),
        LawKind::Nftsmc => g.nftsmc.map(LawParams::Smc),
        LawKind::Anftsmc => g.anftsmc.map(LawParams::Smc),
        LawKind::Proposed => g.proposed.map(LawParams::Smc),
    };
    explicit.unwrap_or_else(|| LawParams::preset(kind, g.preset))
}

/// The parameters of a controller build on an axis for a run of `kind`: the axis's
/// `gains.build` list; without one, the PID gains `[kp, ki, kd]` of a `pid` run (what a
/// build was always given) and none for the other laws.
pub fn build_params_of(axis: &AxisScenario, kind: LawKind) -> Vec<f64> {
    match (&axis.gains.build, law_params_of(axis, kind)) {
        (Some(p), _) => p.clone(),
        (None, LawParams::Pid(g)) => vec![g.kp, g.ki, g.kd],
        (None, LawParams::Smc(_)) => Vec::new(),
    }
}

/// The default label of a run: the law, and the J deviation when there is one.
pub fn default_label(kind: LawKind, dj: f64) -> String {
    if dj == 0.0 {
        kind.name().to_string()
    } else {
        format!("{} dJ={:+.0}%", kind.name(), dj * 100.0)
    }
}

/// Resolves the scenario's runs x seeds, in file order, seed-major within a run.
/// The scenario must have been validated (`load`).
pub fn plan(s: &Scenario, filter: &RunFilter) -> Result<Vec<RunPlan>, PlanError> {
    let seeds = filter.seeds.clone().unwrap_or_else(|| s.seeds.clone());
    let mut plans = Vec::new();
    for (run_index, run) in s.runs.iter().enumerate() {
        if !filter.controllers.is_empty() && !filter.controllers.contains(&run.controller) {
            continue;
        }
        let axes = RunAxes::of(s, run);
        // Validated at load: a scenario built in code with a bad delay models none.
        let command_delay_periods = s
            .command_delay
            .and_then(|d| d.periods_of(s.period_ns).ok())
            .unwrap_or(0);
        for &seed in &seeds {
            plans.push(RunPlan {
                run_index,
                label: run
                    .label
                    .clone()
                    .unwrap_or_else(|| default_label(run.controller, run.dj)),
                controller: run.controller,
                dj: run.dj,
                seed,
                duration_s: s.duration_s,
                plant: PlantConfig {
                    period_ns: s.period_ns,
                    rk4_step_ns: s.rk4_step_ns,
                    dj: run.dj,
                    axes: axes.plant.clone(),
                },
                laws: axes.laws.clone(),
                build_params: axes.build_params.clone(),
                faults: s.faults.clone(),
                command_delay_periods,
                safe_after_misses: DEFAULT_SAFE_AFTER_MISSES,
                rearm_after_commands: s.soak.as_ref().and_then(|k| k.rearm_after_commands),
            });
        }
    }
    if plans.is_empty() {
        return Err(no_run(s, filter));
    }
    Ok(plans)
}

/// One run's axes, resolved (wire order; `None` and empty for an absent axis).
struct RunAxes {
    /// The plant's parameters, with the faults' torque pulses.
    plant: [Option<AxisPlantParams>; AXES],
    /// The law's parameters, its nominal model and the run's reference.
    laws: [Option<(LawParams, NominalModel, Reference)>; AXES],
    /// The parameters a controller build gets.
    build_params: [Vec<f64>; AXES],
}

impl RunAxes {
    /// Resolves every axis of the scenario for `run`.
    fn of(s: &Scenario, run: &RunSpec) -> Self {
        let mut axes: [Option<AxisPlantParams>; AXES] = [None, None, None];
        let mut laws: [Option<(LawParams, NominalModel, Reference)>; AXES] = [None, None, None];
        let mut build_params: [Vec<f64>; AXES] = Default::default();
        for (name, ax) in &s.axes {
            let i = name.index();
            axes[i] = Some(plant_with_pulses(s, ax, i));
            let reference = run.reference.get(name).unwrap_or(&ax.reference).clone();
            if let Some(nominal) = nominal_of(ax) {
                laws[i] = Some((law_params_of(ax, run.controller), nominal, reference));
            }
            build_params[i] = build_params_of(ax, run.controller);
        }
        Self {
            plant: axes,
            laws,
            build_params,
        }
    }
}

/// The plant of axis `i` with the scenario's torque pulse faults on it: a torque pulse fault
/// is the physical plant's own pulse disturbance (the reference model has none).
fn plant_with_pulses(s: &Scenario, ax: &AxisScenario, i: usize) -> AxisPlantParams {
    let mut p = ax.plant.clone();
    for (axis, start_s, duration_s, torque_nm) in faults::PlantFaults::torque_pulses(&s.faults) {
        if let (true, plant_emulator::PlantModel::Physical(ph)) =
            (axis.index() == i, &mut p.dynamics)
        {
            ph.disturbances
                .push(plant_emulator::TorqueDisturbance::Pulse {
                    start_s,
                    duration_s,
                    torque_nm,
                });
        }
    }
    p
}

/// The error of a filter that no run matches: the laws asked for and those the runs use.
fn no_run(s: &Scenario, filter: &RunFilter) -> PlanError {
    let mut available: Vec<&str> = s.runs.iter().map(|r| r.controller.name()).collect();
    available.dedup();
    PlanError::NoRun {
        wanted: filter
            .controllers
            .iter()
            .map(|k| k.name())
            .collect::<Vec<_>>()
            .join(", "),
        available: available.join(", "),
    }
}
