//! Range and consistency checks of a parsed scenario. Each check names the field path of
//! the offending value; `load` turns the path into a line and column.

use controller::{LawKind, ParamError, Reference};
use plant_emulator::{Plant, PlantConfig, PlantError, PlantModel};

use crate::doc::{Axis, AxisScenario, Gate, Scenario};
use crate::locate::FieldPath;
use crate::plan::{law_params_of, nominal_of};

/// A validation failure before it is placed in a file.
#[derive(Debug, Clone, PartialEq)]
pub struct Invalid {
    pub path: FieldPath,
    pub expected: String,
    pub got: String,
}

impl Invalid {
    pub fn new(path: FieldPath, expected: impl Into<String>, got: impl ToString) -> Self {
        Self {
            path,
            expected: expected.into(),
            got: got.to_string(),
        }
    }
}

fn param(base: &FieldPath, e: ParamError) -> Invalid {
    Invalid::new(base.dotted(&e.field), e.expected, e.value)
}

/// The most parameters a controller build's list (`gains.build`) may hold.
pub const MAX_BUILD_PARAMS: usize = 256;

fn finite_positive(path: FieldPath, v: f64) -> Result<(), Invalid> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(Invalid::new(path, "a finite number > 0", v))
    }
}

/// Checks every range the types cannot express.
pub fn validate(s: &Scenario) -> Result<(), Invalid> {
    let root = FieldPath::root();
    check_timing(s, &root)?;
    check_metrics(s, &root)?;
    check_axes(s, &root)?;
    check_runs(s, &root)?;
    check_gates(s, &root)?;
    check_timing_gates(s, &root)?;
    check_command_delay(s, &root)?;
    check_faults(s, &root)?;
    check_soak(s, &root)
}

/// The top-level fields: `name` (a plain file name), `duration_s`, `period_ns`,
/// `rk4_step_ns` (dividing the period) and `seeds` (at least one).
fn check_timing(s: &Scenario, root: &FieldPath) -> Result<(), Invalid> {
    if !crate::limits::is_plain_name(&s.name) {
        return Err(Invalid::new(
            root.key("name"),
            "a plain file name of letters, digits, `.`, `_` and `-` (not `.` or `..`: it names \
             the output folder)",
            format!("{:?}", s.name),
        ));
    }
    finite_positive(root.key("duration_s"), s.duration_s)?;
    if s.period_ns == 0 {
        return Err(Invalid::new(root.key("period_ns"), "an integer > 0", 0));
    }
    crate::limits::check_duration(s.duration_s, s.period_ns)
        .map_err(|e| Invalid::new(root.key("duration_s"), e, s.duration_s))?;
    if s.rk4_step_ns == 0 || s.period_ns % s.rk4_step_ns != 0 {
        return Err(Invalid::new(
            root.key("rk4_step_ns"),
            format!("an integer > 0 that divides period_ns ({})", s.period_ns),
            s.rk4_step_ns,
        ));
    }
    if s.seeds.is_empty() {
        return Err(Invalid::new(root.key("seeds"), "at least one seed", "[]"));
    }
    Ok(())
}

/// `metrics`: the window starts within the run, the pre-disturbance window ends after its
/// start, the convergence band is positive.
fn check_metrics(s: &Scenario, root: &FieldPath) -> Result<(), Invalid> {
    let m = &s.metrics;
    let mp = root.key("metrics");
    if !(m.window_start_s.is_finite() && m.window_start_s >= 0.0 && m.window_start_s < s.duration_s)
    {
        return Err(Invalid::new(
            mp.key("window_start_s"),
            format!("a number in [0, duration_s = {})", s.duration_s),
            m.window_start_s,
        ));
    }
    if !(m.pre_disturbance_end_s.is_finite() && m.pre_disturbance_end_s > m.window_start_s) {
        return Err(Invalid::new(
            mp.key("pre_disturbance_end_s"),
            format!("a number > window_start_s = {}", m.window_start_s),
            m.pre_disturbance_end_s,
        ));
    }
    finite_positive(mp.key("convergence_band_deg"), m.convergence_band_deg)
}

/// `axes`: at least one, and each axis valid ([`check_axis`]).
fn check_axes(s: &Scenario, root: &FieldPath) -> Result<(), Invalid> {
    if s.axes.is_empty() {
        return Err(Invalid::new(
            root.key("axes"),
            "at least one of A, R, P",
            "{}",
        ));
    }
    for (name, ax) in &s.axes {
        check_axis(s, &root.key("axes").key(name.as_str()), *name, ax)?;
    }
    Ok(())
}

/// One axis at `ap`: its plant, its nominal model (required for a physical plant), every
/// law's parameters, its build parameters (at most [`MAX_BUILD_PARAMS`]) and its reference.
fn check_axis(s: &Scenario, ap: &FieldPath, name: Axis, ax: &AxisScenario) -> Result<(), Invalid> {
    check_plant(s, ap, name, ax)?;
    match (&ax.nominal, &ax.plant.dynamics) {
        (Some(n), _) => n.validate().map_err(|e| param(&ap.key("nominal"), e))?,
        (None, PlantModel::Physical(_)) => {
            return Err(Invalid::new(
                ap.key("nominal"),
                "a nominal model {a0_per_s, b0_rad_s2_per_u} for a physical plant (spec 10.5)",
                "nothing",
            ))
        }
        (None, PlantModel::Reference(_)) => {}
    }
    for kind in LawKind::ALL {
        law_params_of(ax, kind)
            .validate()
            .map_err(|e| param(&ap.key("gains").key(kind.name()), e))?;
    }
    if let Some(b) = &ax.gains.build {
        if b.len() > MAX_BUILD_PARAMS {
            return Err(Invalid::new(
                ap.key("gains").key("build"),
                "at most 256 numbers (the parameters of a controller build)",
                format!("{} numbers", b.len()),
            ));
        }
    }
    ax.reference
        .validate()
        .map_err(|e| param(&ap.key("reference"), e))?;
    debug_assert!(nominal_of(ax).is_some());
    Ok(())
}

/// An axis's `plant`: the plant checks its own parameters, so this builds a one-axis plant.
fn check_plant(s: &Scenario, ap: &FieldPath, name: Axis, ax: &AxisScenario) -> Result<(), Invalid> {
    let mut axes = [None, None, None];
    axes[name.index()] = Some(ax.plant.clone());
    let cfg = PlantConfig {
        period_ns: s.period_ns,
        rk4_step_ns: s.rk4_step_ns,
        dj: 0.0,
        axes,
    };
    if let Err(e) = Plant::new(&cfg, 0) {
        return Err(match e {
            PlantError::Param {
                field,
                expected,
                value,
                ..
            } => Invalid::new(ap.key("plant").dotted(&field), expected, value),
            other => Invalid::new(ap.key("plant"), "a valid plant", other),
        });
    }
    Ok(())
}

/// `runs`: at least one; each with `dj` in (-1, 1) and reference overrides only for axes
/// of the scenario, each valid.
fn check_runs(s: &Scenario, root: &FieldPath) -> Result<(), Invalid> {
    if s.runs.is_empty() {
        return Err(Invalid::new(root.key("runs"), "at least one run", "[]"));
    }
    for (i, run) in s.runs.iter().enumerate() {
        let rp = root.key("runs").index(i);
        if !(run.dj.is_finite() && run.dj > -1.0 && run.dj < 1.0) {
            return Err(Invalid::new(rp.key("dj"), "a fraction in (-1, 1)", run.dj));
        }
        for (name, r) in &run.reference {
            let p = rp.key("reference").key(name.as_str());
            if !s.axes.contains_key(name) {
                return Err(Invalid::new(p, axes_list(s), name.as_str()));
            }
            r.validate().map_err(|e| param(&p, e))?;
        }
    }
    Ok(())
}

/// `gates`: each valid ([`check_gate`]).
fn check_gates(s: &Scenario, root: &FieldPath) -> Result<(), Invalid> {
    for (i, g) in s.gates.iter().enumerate() {
        check_gate(s, root.key("gates").index(i), g)?;
    }
    Ok(())
}

/// One gate at `gp`: an axis of the scenario, a metric every run's reference for that axis
/// offers, a `max` or a `min`, and a law that one of the runs uses.
fn check_gate(s: &Scenario, gp: FieldPath, g: &Gate) -> Result<(), Invalid> {
    let Some(ax) = s.axes.get(&g.axis) else {
        return Err(Invalid::new(gp.key("axis"), axes_list(s), g.axis.as_str()));
    };
    let first = g
        .metric
        .trim_start_matches('/')
        .split('/')
        .next()
        .unwrap_or("");
    // Every run's reference for this axis must offer the metric.
    let refs = std::iter::once(&ax.reference)
        .chain(s.runs.iter().filter_map(|r| r.reference.get(&g.axis)));
    for r in refs {
        let names = metric_names(r);
        if !names.contains(&first) {
            return Err(Invalid::new(
                gp.key("metric"),
                format!("one of {}", names.join(", ")),
                format!("\"{}\"", g.metric),
            ));
        }
    }
    if g.max.is_none() && g.min.is_none() {
        return Err(Invalid::new(gp, "a gate with `max` or `min`", "neither"));
    }
    if let Some(c) = g.controller {
        if !s.runs.iter().any(|r| r.controller == c) {
            return Err(Invalid::new(
                gp.key("controller"),
                "a law that one of the runs uses",
                c.name(),
            ));
        }
    }
    Ok(())
}

/// `timing_gates`: a round-trip bound, when given, is positive.
fn check_timing_gates(s: &Scenario, root: &FieldPath) -> Result<(), Invalid> {
    let tg = &s.timing_gates;
    if let Some(p99) = tg.max_round_trip_p99_us {
        finite_positive(root.key("timing_gates").key("max_round_trip_p99_us"), p99)?;
    }
    Ok(())
}

/// `command_delay`, when given: a whole number of periods.
fn check_command_delay(s: &Scenario, root: &FieldPath) -> Result<(), Invalid> {
    if let Some(d) = &s.command_delay {
        d.periods_of(s.period_ns)
            .map_err(|(field, expected, got)| {
                let p = root.key("command_delay");
                Invalid::new(
                    if field.is_empty() { p } else { p.key(field) },
                    expected,
                    got,
                )
            })?;
    }
    Ok(())
}

/// `faults`: the entries themselves ([`faults::validate`]), then each fault's axis: one of
/// the scenario's, with the physical plant model for a torque pulse.
fn check_faults(s: &Scenario, root: &FieldPath) -> Result<(), Invalid> {
    if let Err(e) = faults::validate(&s.faults, s.duration_s) {
        let mut p = root.key("faults").index(e.index);
        if !e.field.is_empty() {
            p = p.dotted(&e.field);
        }
        return Err(Invalid::new(p, e.expected, e.value));
    }
    for (i, f) in s.faults.iter().enumerate() {
        let fp = root.key("faults").index(i).key("fault");
        if let Some(a) = f.fault.axis() {
            let name = [Axis::A, Axis::R, Axis::P][a.index()];
            let Some(ax) = s.axes.get(&name) else {
                return Err(Invalid::new(
                    fp.key(f.fault.kind()).key("axis"),
                    axes_list(s),
                    name.as_str(),
                ));
            };
            if matches!(f.fault, faults::Fault::TorquePulse { .. })
                && !matches!(ax.plant.dynamics, PlantModel::Physical(_))
            {
                return Err(Invalid::new(
                    fp.key("torque_pulse").key("axis"),
                    "an axis with the physical plant model (the reference model has no torque input)",
                    name.as_str(),
                ));
            }
        }
    }
    Ok(())
}

/// `soak`, when given: its duration (positive, within the limits), its recovery and settle
/// times (>= 0) and its tracking bounds (positive, for axes of the scenario).
fn check_soak(s: &Scenario, root: &FieldPath) -> Result<(), Invalid> {
    if let Some(sk) = &s.soak {
        let sp = root.key("soak");
        if let Some(d) = sk.duration_s {
            finite_positive(sp.key("duration_s"), d)?;
            crate::limits::check_duration(d, s.period_ns)
                .map_err(|e| Invalid::new(sp.key("duration_s"), e, d))?;
        }
        if !(sk.fault_recovery_s.is_finite() && sk.fault_recovery_s >= 0.0) {
            return Err(Invalid::new(
                sp.key("fault_recovery_s"),
                "a time >= 0 s",
                sk.fault_recovery_s,
            ));
        }
        if !(sk.settle_s.is_finite() && sk.settle_s >= 0.0) {
            return Err(Invalid::new(
                sp.key("settle_s"),
                "a time >= 0 s",
                sk.settle_s,
            ));
        }
        for (name, v) in &sk.max_tracking_error_deg {
            let p = sp.key("max_tracking_error_deg").key(name.as_str());
            if !s.axes.contains_key(name) {
                return Err(Invalid::new(p, axes_list(s), name.as_str()));
            }
            finite_positive(p, *v)?;
        }
    }
    Ok(())
}

fn axes_list(s: &Scenario) -> String {
    let names: Vec<&str> = s.axes.keys().map(|a: &Axis| a.as_str()).collect();
    format!("an axis of the scenario ({})", names.join(", "))
}

/// The metric names a gate may use for an axis with this reference (first path segment).
pub fn metric_names(reference: &Reference) -> &'static [&'static str] {
    match reference {
        Reference::Sine { .. } => &[
            "pos_mae_deg",
            "pos_rms_deg",
            "spd_mae_dps",
            "spd_rms_dps",
            "rms_deg",
            "mean_error_deg",
            "convergence_s",
            "phase_lag_rad",
            "pre_disturbance",
            "u_sat_fraction",
            "du_rms",
        ],
        Reference::Steps { .. } => &["steps", "u_sat_fraction", "du_rms"],
        Reference::Hold { .. } => &[
            "pos_mae_deg",
            "pos_rms_deg",
            "spd_mae_dps",
            "spd_rms_dps",
            "rms_deg",
            "mean_error_deg",
            "u_sat_fraction",
            "du_rms",
        ],
    }
}
