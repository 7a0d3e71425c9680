//! Dynamics of one axis: the reference plant (spec section 2) and the physical plant
//! (spec section 10), integrated by classic RK4 at the inner step `h` with the command held
//! (ZOH) over the period (spec section 4).
//!
//! # Time grid
//!
//! Period k covers `[t_k, t_k + Ts)`, `t_k = k Ts`, with `N = Ts/h` sub-steps. Every
//! exogenous input (delta, Td, base motion) is evaluated at the RK4 stage times `t`, `t + h/2`,
//! `t + h` of each sub-step. These lie on the half-step grid `t_n = n h/2`,
//! `n = 2 k N + m`, `m = 0..=2N`, and are computed from the integer `n` (no accumulated drift).
//! The sinusoids on this grid are advanced by an exact rotation
//! `(s, c)_{n+1} = (s cos(w h/2) + c sin(w h/2), c cos(w h/2) - s sin(w h/2))`, re-seeded with
//! `sin_cos(w t_k + phi)` at the start of every period, so a step costs no trigonometric call
//! per stage (the rotation error over one period is ~1e-14, far below the RK4 error).
//! A time threshold `t >= t0` (onset, step start, pulse window) is tested with a tolerance of
//! `1e-6 h/2`, so a threshold on the grid is met at its own grid point whatever the rounding.
//! The piecewise-constant inputs (delta_add with its per-period draw r_k, Td steps and pulses)
//! are evaluated at the last stage `t + h` of a sub-step as their left limit (their value on
//! the sub-step's own interval), and at `t` and `t + h/2` as their right limit. A jump on a
//! sub-step boundary is then integrated exactly instead of leaking `h/6` of it into the
//! preceding sub-step; in particular the last stage of period k uses `r_k`, not `r_{k+1}`.
//!
//! # Hard stops
//!
//! After each sub-step, if `|theta| > L` then `theta = sgn(theta) L` and the rate is zeroed
//! if it points outward (`omega sgn(theta) > 0`): an inelastic stop. With base motion the stop
//! is applied to the inertial angle, consistently with the encoder convention of
//! [`crate::sensors`] (carrier attitude compensated).

use crate::params::{AxisPlantParams, FrictionParams, PlantModel, Saturation};
use crate::sensors::Sensors;
use crate::{status, Axis, AxisSample, PlantError, AXIS_COUNT};

/// Standard gravity g, m/s^2.
pub(crate) const STANDARD_GRAVITY_M_S2: f64 = 9.80665;

/// `exp(-x^2)` is taken as 0 beyond `x^2 = 40` (the Stribeck term is then < 1e-17 (Ts - Tc)).
const STRIBECK_CUTOFF_X2: f64 = 40.0;

/// Relative tolerance of a time threshold, in units of the half step `h/2`.
const TIME_TOLERANCE_HALF_STEPS: f64 = 1e-6;

/// Which one-sided value a piecewise-constant input takes at a stage time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Side {
    /// The value on `[t, t + eps)`: stages `t` and `t + h/2`.
    Right,
    /// The value on `(t - eps, t]`: stage `t + h` (the end of the sub-step's interval).
    Left,
}

/// Whether the window `[t0, t1)` covers `t` from the given side (with the tolerance `tol`):
/// right: `t0 <= t < t1`; left: `t0 < t <= t1`. `t1 = inf` is an open-ended window.
#[inline]
fn in_window(t_s: f64, t0_s: f64, t1_s: f64, side: Side, tol_s: f64) -> bool {
    match side {
        Side::Right => t_s >= t0_s - tol_s && t_s < t1_s - tol_s,
        Side::Left => t_s > t0_s + tol_s && t_s <= t1_s + tol_s,
    }
}

// ---------------------------------------------------------------------------------------------
// Small building blocks
// ---------------------------------------------------------------------------------------------

/// The saturation `Phi(u)` of spec section 2 (Eq. 3).
#[derive(Debug, Clone, Copy)]
struct Sat {
    phi_max: f64,
    shape: Saturation,
}

impl Sat {
    /// `Phi(u) = phi_max tanh(u / phi_max)` (tanh) or `clamp(u, -phi_max, phi_max)` (clip).
    #[inline]
    fn apply(&self, u: f64) -> f64 {
        match self.shape {
            Saturation::Tanh => self.phi_max * libm::tanh(u / self.phi_max),
            Saturation::Clip => u.clamp(-self.phi_max, self.phi_max),
        }
    }
}

/// A sinusoid `(sin, cos)(w t + phi)` sampled on the half-step grid by exact rotation.
#[derive(Debug, Clone, Copy)]
struct Oscillator {
    /// w, rad/s.
    omega_rad_s: f64,
    /// phi, rad.
    phase_rad: f64,
    /// `cos(w h/2)`.
    rot_cos: f64,
    /// `sin(w h/2)`.
    rot_sin: f64,
    /// `sin(w t_n + phi)`.
    sin: f64,
    /// `cos(w t_n + phi)`.
    cos: f64,
}

impl Oscillator {
    fn new(omega_rad_s: f64, phase_rad: f64) -> Self {
        Self {
            omega_rad_s,
            phase_rad,
            rot_cos: 1.0,
            rot_sin: 0.0,
            sin: libm::sin(phase_rad),
            cos: libm::cos(phase_rad),
        }
    }

    /// Sets the rotation `(cos, sin)(w dt)` of one half step `dt = h/2`.
    fn set_half_step(&mut self, half_h_s: f64) {
        let (s, c) = libm::sincos(self.omega_rad_s * half_h_s);
        self.rot_sin = s;
        self.rot_cos = c;
    }

    /// `(sin, cos) = sin_cos(w t + phi)`, exactly.
    #[inline]
    fn seed(&mut self, t_s: f64) {
        let (s, c) = libm::sincos(self.omega_rad_s * t_s + self.phase_rad);
        self.sin = s;
        self.cos = c;
    }

    /// `t -> t + h/2`: `sin(a + b) = sin a cos b + cos a sin b`,
    /// `cos(a + b) = cos a cos b - sin a sin b`.
    #[inline]
    fn advance(&mut self) {
        let s = self.sin * self.rot_cos + self.cos * self.rot_sin;
        let c = self.cos * self.rot_cos - self.sin * self.rot_sin;
        self.sin = s;
        self.cos = c;
    }
}

/// The integration grid of the current run.
#[derive(Debug, Clone, Copy)]
struct Grid {
    /// N = Ts / h (0 until the first step).
    substeps: u32,
    /// h, s.
    h_s: f64,
    /// h/2, s.
    half_h_s: f64,
    /// Tolerance of a time threshold, s.
    tol_s: f64,
}

impl Grid {
    /// `t_n = n h/2`, computed from the integer index.
    #[inline]
    fn time_s(&self, n: u64) -> f64 {
        n as f64 * self.half_h_s
    }
}

/// The true state of one axis.
#[derive(Debug, Clone, Copy, Default)]
struct State {
    /// theta, rad (inertial).
    theta_rad: f64,
    /// omega = theta', rad/s (inertial).
    omega_rad_s: f64,
    /// i, A (0 for the reference model).
    current_a: f64,
}

/// Inelastic hard stop: if `|theta| > L` then `theta = sgn(theta) L` and `omega = 0` when
/// `omega sgn(theta) > 0`. Returns `|theta| >= L` (the axis is at the stop).
#[inline]
fn hard_stop(st: &mut State, limit_rad: Option<f64>) -> bool {
    let Some(l) = limit_rad else {
        return false;
    };
    if st.theta_rad > l {
        st.theta_rad = l;
        if st.omega_rad_s > 0.0 {
            st.omega_rad_s = 0.0;
        }
    } else if st.theta_rad < -l {
        st.theta_rad = -l;
        if st.omega_rad_s < 0.0 {
            st.omega_rad_s = 0.0;
        }
    }
    st.theta_rad.abs() >= l
}

/// `sin(x0 + d)` from `(s0, c0) = sin_cos(x0)`: `s0 cos d + c0 sin d`, with the Taylor series
/// of `sin d`, `cos d` to 7th/6th order for `|d| < 1e-2` (truncation < 1e-23) and a direct
/// `sin(x0 + d)` beyond.
#[inline(always)]
fn sin_offset(x0: f64, s0: f64, c0: f64, d: f64) -> f64 {
    sin_cos_offset(x0, s0, c0, d).0
}

/// `sin_cos(x0 + d)` from `(s0, c0) = sin_cos(x0)`:
/// `(s0 cos d + c0 sin d, c0 cos d - s0 sin d)`, with the series of [`sin_offset`].
#[inline(always)]
fn sin_cos_offset(x0: f64, s0: f64, c0: f64, d: f64) -> (f64, f64) {
    if d.abs() < 1e-2 {
        const S3: f64 = -1.0 / 6.0;
        const S5: f64 = 1.0 / 120.0;
        const S7: f64 = -1.0 / 5040.0;
        const C2: f64 = -0.5;
        const C4: f64 = 1.0 / 24.0;
        const C6: f64 = -1.0 / 720.0;
        let d2 = d * d;
        let sin_d = d + d * d2 * (S3 + d2 * (S5 + d2 * S7));
        let cos_d = 1.0 + d2 * (C2 + d2 * (C4 + d2 * C6));
        (s0 * cos_d + c0 * sin_d, c0 * cos_d - s0 * sin_d)
    } else {
        libm::sincos(x0 + d)
    }
}

fn param_err(
    axis: Axis,
    field: impl Into<String>,
    expected: &'static str,
    value: f64,
) -> PlantError {
    PlantError::Param {
        axis: axis.name(),
        field: field.into(),
        expected,
        value,
    }
}

/// Parameter checks, each naming the field as written in the scenario JSON.
struct Check(Axis);

impl Check {
    fn positive(&self, field: impl Into<String>, v: f64) -> Result<(), PlantError> {
        if v > 0.0 && v.is_finite() {
            Ok(())
        } else {
            Err(param_err(self.0, field, "> 0 and finite", v))
        }
    }
    fn non_negative(&self, field: impl Into<String>, v: f64) -> Result<(), PlantError> {
        if v >= 0.0 && v.is_finite() {
            Ok(())
        } else {
            Err(param_err(self.0, field, ">= 0 and finite", v))
        }
    }
    fn finite(&self, field: impl Into<String>, v: f64) -> Result<(), PlantError> {
        if v.is_finite() {
            Ok(())
        } else {
            Err(param_err(self.0, field, "finite", v))
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Reference plant (spec section 2)
// ---------------------------------------------------------------------------------------------

/// `delta(t) = scale (sin(0.01 pi t) + cos(2 t) + sin(50 pi t) + delta_add(t))`,
/// `delta_add = 0` for `t < onset`, `1 + r_k` for `t >= onset`.
#[derive(Debug, Clone)]
struct PaperDisturbance {
    onset_s: f64,
    scale: f64,
    /// `sin(0.01 pi t)`.
    slow: Oscillator,
    /// `cos(2 t)`.
    mid: Oscillator,
    /// `sin(50 pi t)`.
    fast: Oscillator,
}

impl PaperDisturbance {
    fn oscillators(&mut self) -> [&mut Oscillator; 3] {
        [&mut self.slow, &mut self.mid, &mut self.fast]
    }

    /// `delta(t_n)` in rad/s^2, from the oscillators (which must be at `t_n`) and the draw `r_k`,
    /// `delta_add` taken from `side`.
    #[inline]
    fn delta_rad_s2(&self, t_s: f64, r_k: f64, side: Side, tol_s: f64) -> f64 {
        let add = if in_window(t_s, self.onset_s, f64::INFINITY, side, tol_s) {
            1.0 + r_k
        } else {
            0.0
        };
        self.scale * (self.slow.sin + self.mid.cos + self.fast.sin + add)
    }
}

mod physical;
mod reference;

use physical::{DriveModel, PeriodInputs, PhysicalModel};
use reference::ReferenceModel;

// ---------------------------------------------------------------------------------------------
// The axis
// ---------------------------------------------------------------------------------------------

// The reference variant is larger because of its ChaCha8 state; there is one per axis and it
// never moves in the hot loop, so boxing would only add an indirection.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone)]
enum Model {
    Reference(ReferenceModel),
    Physical(PhysicalModel),
}

/// One simulated axis: dynamics, hard stops and sensors.
#[derive(Debug, Clone)]
pub(crate) struct AxisSim {
    model: Model,
    /// L, rad; `None` for a continuous axis.
    travel_limit_rad: Option<f64>,
    sensors: Sensors,
    /// Ts, s.
    period_s: f64,
    grid: Grid,
    state: State,
    /// Status bits of the current state.
    status: u32,
}

impl AxisSim {
    /// Validates `params` and builds the axis at `t = 0`: `theta(0) = initial_angle_deg`
    /// (in rad), `omega(0) = 0`, `i(0) = 0`, `J = J0 (1 + dj)`.
    pub(crate) fn new(
        axis: Axis,
        params: &AxisPlantParams,
        dj: f64,
        period_s: f64,
        seed: u64,
    ) -> Result<Self, PlantError> {
        let c = Check(axis);
        c.positive("period_s", period_s)?;
        let model = match &params.dynamics {
            PlantModel::Reference(p) => Model::Reference(ReferenceModel::new(axis, p, dj, seed)?),
            PlantModel::Physical(p) => Model::Physical(PhysicalModel::new(axis, p, dj)?),
        };
        let travel_limit_rad = match params.travel_limit_deg {
            None => None,
            Some(l) => {
                c.positive("travel_limit_deg", l)?;
                Some(l.to_radians())
            }
        };
        c.finite("initial_angle_deg", params.initial_angle_deg)?;
        let theta0 = params.initial_angle_deg.to_radians();
        if let Some(l) = travel_limit_rad {
            if theta0.abs() > l {
                return Err(param_err(
                    axis,
                    "initial_angle_deg",
                    "within +/- travel_limit_deg",
                    params.initial_angle_deg,
                ));
            }
        }
        let sensors = Sensors::new(axis, &params.sensors, period_s, seed)?;
        let state = State {
            theta_rad: theta0,
            ..State::default()
        };
        let mut status = 0;
        if travel_limit_rad.is_some_and(|l| theta0.abs() >= l) {
            status |= status::AT_STOP;
        }
        if let Model::Physical(m) = &model {
            if m.initially_stuck(&state) {
                status |= status::STUCK;
            }
        }
        Ok(Self {
            model,
            travel_limit_rad,
            sensors,
            period_s,
            grid: Grid {
                substeps: 0,
                h_s: 0.0,
                half_h_s: 0.0,
                tol_s: 0.0,
            },
            state,
            status,
        })
    }

    /// The sub-steps of this axis per period when the run asks for `substeps`: those, or for
    /// a [`crate::PhysicalIntegrator::Fast`] axis at most as many as sub-steps of
    /// [`crate::FAST_STEP_NS`] cover the period, and for an inductive voltage drive (whose
    /// current RK4 still integrates) enough that `h R / L <= 1/2` (RK4 is stable to 2.8).
    fn substeps_for(&self, substeps: u32) -> u32 {
        match &self.model {
            Model::Physical(m) if m.fast => {
                let period_ns = (self.period_s * 1e9).round() as u64;
                let mut fast = period_ns.div_ceil(crate::FAST_STEP_NS);
                if let DriveModel::VoltageInductive { inv_l_per_h } = m.drive {
                    let stable = (2.0 * self.period_s * m.r_ohm * inv_l_per_h).ceil();
                    fast = fast.max(stable.min(f64::from(u32::MAX)) as u64);
                }
                substeps.min(u32::try_from(fast.max(1)).unwrap_or(u32::MAX))
            }
            _ => substeps,
        }
    }

    /// (Re)builds the grid `h = Ts / N` if N changed.
    fn ensure_grid(&mut self, substeps: u32) {
        if self.grid.substeps == substeps {
            return;
        }
        let h_s = self.period_s / f64::from(substeps);
        let half_h_s = 0.5 * h_s;
        self.grid = Grid {
            substeps,
            h_s,
            half_h_s,
            tol_s: TIME_TOLERANCE_HALF_STEPS * half_h_s,
        };
        match &mut self.model {
            Model::Reference(m) => m.set_half_step(half_h_s),
            Model::Physical(m) => m.set_half_step(half_h_s),
        }
    }

    /// Applies runtime changes of the plant (fault injection), relative to the configured
    /// values: physical model `J = J_cfg * inertia_scale`, `Tc, Ts, bv = cfg * friction_scale`;
    /// reference model `A = A_cfg friction_scale / inertia_scale`, `B = B_cfg / inertia_scale`
    /// (its `A` is the viscous damping over J). `AxisModifiers::default()` restores the
    /// configuration exactly.
    pub(crate) fn set_modifiers(&mut self, m: crate::AxisModifiers) {
        match &mut self.model {
            Model::Physical(p) => {
                p.j_kg_m2 = p.base_j_kg_m2 * m.inertia_scale;
                p.inv_j = 1.0 / p.j_kg_m2;
                let f = p.base_friction;
                p.friction = FrictionParams {
                    coulomb_nm: f.coulomb_nm * m.friction_scale,
                    static_nm: f.static_nm * m.friction_scale,
                    viscous_nm_s_per_rad: f.viscous_nm_s_per_rad * m.friction_scale,
                    ..f
                };
            }
            Model::Reference(r) => {
                r.a_per_s = r.base_a_per_s * m.friction_scale / m.inertia_scale;
                r.b_rad_s2_per_u = r.base_b_rad_s2_per_u / m.inertia_scale;
            }
        }
    }

    /// The sample at `t_k`: the true state, the sensor readings (drawing the sensor noise of
    /// period k) and the status bits. Call exactly once per period, before [`AxisSim::step`].
    pub(crate) fn measure(&mut self) -> AxisSample {
        let st = self.state;
        let r = self.sensors.read(st.theta_rad, st.omega_rad_s);
        AxisSample {
            angle_rad: st.theta_rad,
            rate_rad_s: st.omega_rad_s,
            current_a: st.current_a,
            measured_angle_rad: r.angle_rad,
            measured_rate_rad_s: r.rate_rad_s,
            encoder_counts: r.encoder_counts,
            gyro_lsb: r.gyro_lsb,
            status: self.status,
        }
    }
}

/// A physical axis over one period: its model, state, held inputs and limits.
struct Lane<'a> {
    m: &'a mut PhysicalModel,
    /// The half step at the period's start, `2 k N`.
    n0: u64,
    st: &'a mut State,
    status: &'a mut u32,
    p: PeriodInputs,
    g: Grid,
    limit_rad: Option<f64>,
}

/// The sub-steps of one period for the physical axes `lanes`, interleaved stage by stage:
/// RK4 stage s of sub-step j for every axis, then stage s + 1. The axes are independent, so
/// this is the same arithmetic as one axis after the other, but the processor overlaps the
/// axes' dependency chains (each stage is a serial chain: Tg expansion, friction with its
/// `exp`, the slope). One axis alone takes whole sub-steps (no call per stage).
/// The lanes must share their grid (the same `n0` and sub-steps).
#[inline(always)]
fn run_lanes<const NL: usize>(mut lanes: [Lane<'_>; NL]) {
    let (substeps, n0) = (lanes[0].g.substeps, lanes[0].n0);
    for j in 0..u64::from(substeps) {
        let n = n0 + 2 * j;
        if NL == 1 {
            let l = &mut lanes[0];
            (l.p.stages[4])(l.m, l.st, &mut l.p, n, &l.g, l.limit_rad);
            continue;
        }
        for s in 0..4 {
            for l in lanes.iter_mut() {
                (l.p.stages[s])(l.m, l.st, &mut l.p, n, &l.g, l.limit_rad);
            }
        }
    }
    for l in lanes {
        *l.status = l.m.end_period(l.st, &l.p);
    }
}

/// Period k for every present axis: holds `u` (per axis) over `[t_k, t_k + Ts)` and takes
/// `substeps` RK4 steps of `h = Ts / substeps` (a fast physical axis: its own count,
/// [`AxisSim::substeps_for`]), the sub-step j starting at `t = (k N + j) h`.
pub(crate) fn step_axes(
    axes: &mut [Option<AxisSim>; AXIS_COUNT],
    k: u64,
    u: [f64; AXIS_COUNT],
    substeps: u32,
) {
    let substeps = substeps.max(1);
    let mut lanes: [Option<Lane<'_>>; AXIS_COUNT] = [None, None, None];
    let mut count = 0;
    for (ax, &ui) in axes.iter_mut().zip(u.iter()) {
        let Some(a) = ax.as_mut() else {
            continue;
        };
        a.ensure_grid(a.substeps_for(substeps));
        let g = a.grid;
        let n0 = 2 * k * u64::from(g.substeps);
        match &mut a.model {
            Model::Reference(m) => {
                a.status = m.step(&mut a.state, n0, ui, &g, a.travel_limit_rad);
            }
            Model::Physical(m) => {
                let p = m.begin_period(&a.state, n0, ui, &g);
                lanes[count] = Some(Lane {
                    m,
                    n0,
                    st: &mut a.state,
                    status: &mut a.status,
                    p,
                    g,
                    limit_rad: a.travel_limit_rad,
                });
                count += 1;
            }
        }
    }
    let first = lanes[0].as_ref().map_or(0, |l| l.g.substeps);
    let shared = lanes.iter().flatten().all(|l| l.g.substeps == first);
    if !shared {
        // Axes on different grids (fast and RK4 mixed): one after the other.
        for l in lanes.into_iter().flatten() {
            run_lanes([l]);
        }
        return;
    }
    let mut it = lanes.into_iter().flatten();
    let mut next = || it.next().expect("lane");
    match count {
        0 => {}
        1 => run_lanes([next()]),
        2 => run_lanes([next(), next()]),
        _ => run_lanes([next(), next(), next()]),
    }
}

#[cfg(test)]
#[allow(clippy::disallowed_methods)] // expected values in std maths, with tolerances
mod tests {
    use super::*;
    use crate::params::*;
    use std::f64::consts::PI;

    fn reference(dj: f64) -> ReferenceModel {
        let p = ReferencePlantParams {
            a0_per_s: 0.5,
            b0_rad_s2_per_u: 25.0,
            j0_kg_m2: 0.255,
            phi_max: 28.0,
            saturation: Saturation::Tanh,
            disturbance: ReferenceDisturbance::None,
            integrator: Integrator::Rk4,
        };
        ReferenceModel::new(Axis::A, &p, dj, 0).unwrap()
    }

    #[test]
    fn inertia_deviation_scales_a_and_b_by_j0_over_j() {
        for dj in [0.0, -0.15, 0.15] {
            let m = reference(dj);
            let j = 0.255 * (1.0 + dj);
            let ratio = 0.255 / j;
            assert!((m.a_per_s - 0.5 * ratio).abs() <= 1e-15);
            assert!((m.b_rad_s2_per_u - 25.0 * ratio).abs() <= 1e-13);
        }
        let m = reference(0.15);
        assert!((m.a_per_s - 0.5 / 1.15).abs() < 1e-15);
        assert!((m.b_rad_s2_per_u - 25.0 / 1.15).abs() < 1e-13);
    }

    #[test]
    fn oscillator_tracks_sin_over_a_period() {
        let mut o = Oscillator::new(50.0 * PI, 0.3);
        let hh = 5e-6;
        o.set_half_step(hh);
        let t0 = 1.234;
        o.seed(t0);
        for n in 1..=200u32 {
            o.advance();
            let t = t0 + f64::from(n) * hh;
            let want = (50.0 * PI * t + 0.3).sin();
            assert!((o.sin - want).abs() < 1e-12, "n {n}");
        }
    }

    #[test]
    fn sin_offset_matches_sin() {
        for &x0 in &[0.0, 0.7, -2.0, 3.1] {
            let (s0, c0) = f64::sin_cos(x0);
            for &d in &[0.0, 1e-9, -3e-5, 9e-3, -0.2] {
                let got = sin_offset(x0, s0, c0, d);
                assert!((got - (x0 + d).sin()).abs() < 1e-15, "{x0} {d}");
            }
        }
    }

    #[test]
    fn friction_curve_is_continuous_at_the_static_level() {
        let p = PhysicalPlantParams {
            j0_kg_m2: 0.255,
            motor: MotorParams {
                resistance_ohm: 5.45,
                inductance_h: 3.57e-3,
                kt_nm_per_a: 1.7,
                ke_v_s_per_rad: 1.7,
                current_limit_a: 5.0,
                phi_max: 28.0,
                saturation: Saturation::Tanh,
                drive: Drive::Voltage,
            },
            friction: FrictionParams {
                coulomb_nm: 0.3,
                static_nm: 0.45,
                stribeck_rad_s: 0.005,
                viscous_nm_s_per_rad: 0.05,
                stick_band_rad_s: 1e-4,
            },
            imbalance: Imbalance::None,
            disturbances: vec![],
            base_motion: None,
            integrator: PhysicalIntegrator::Rk4,
        };
        let m = PhysicalModel::new(Axis::A, &p, 0.0).unwrap();
        // Just outside the band the slip friction is ~Ts; far away it is Tc + bv w.
        let near = m.friction_nm(1.0001e-4, 0.0);
        assert!((near - 0.45).abs() < 1e-3, "{near}");
        let far = m.friction_nm(-1.0, 0.0);
        assert!((far - (-0.3 - 0.05)).abs() < 1e-12, "{far}");
        // In the band it balances the net torque up to Ts.
        assert_eq!(m.friction_nm(0.0, 0.2), 0.2);
        assert_eq!(m.friction_nm(5e-5, -0.9), -0.45);
    }
}
