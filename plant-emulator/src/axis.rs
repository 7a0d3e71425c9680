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

use crate::params::{
    AxisPlantParams, BaseMotion, Drive, FrictionParams, Imbalance, MotorParams,
    PhysicalPlantParams, PlantModel, ReferenceDisturbance, ReferencePlantParams, Saturation,
    TorqueDisturbance,
};
use crate::rng::{Purpose, Stream};
use crate::sensors::Sensors;
use crate::{status, Axis, AxisSample, PlantError, AXIS_COUNT};
use std::f64::consts::{FRAC_PI_2, PI};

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

/// `theta'' = -A theta' + B Phi(u) + delta(t)`, `A = A0 J0/J`, `B = B0 J0/J`.
#[derive(Debug, Clone)]
struct ReferenceModel {
    /// A, 1/s.
    a_per_s: f64,
    /// B, rad/s^2 per unit u.
    b_rad_s2_per_u: f64,
    /// A and B as configured, before any [`AxisModifiers`].
    base_a_per_s: f64,
    base_b_rad_s2_per_u: f64,
    sat: Sat,
    disturbance: Option<PaperDisturbance>,
    /// The stream of the draws `r_k`.
    rng: Stream,
}

impl ReferenceModel {
    fn new(axis: Axis, p: &ReferencePlantParams, dj: f64, seed: u64) -> Result<Self, PlantError> {
        let c = Check(axis);
        c.finite("dynamics.reference.a0_per_s", p.a0_per_s)?;
        c.finite("dynamics.reference.b0_rad_s2_per_u", p.b0_rad_s2_per_u)?;
        c.positive("dynamics.reference.j0_kg_m2", p.j0_kg_m2)?;
        c.positive("dynamics.reference.phi_max", p.phi_max)?;
        let j_kg_m2 = p.j0_kg_m2 * (1.0 + dj);
        if !(j_kg_m2 > 0.0 && j_kg_m2.is_finite()) {
            return Err(PlantError::InertiaDeviation(dj));
        }
        let disturbance = match p.disturbance {
            ReferenceDisturbance::None => None,
            ReferenceDisturbance::Paper { onset_s, scale } => {
                c.finite("dynamics.reference.disturbance.paper.onset_s", onset_s)?;
                c.finite("dynamics.reference.disturbance.paper.scale", scale)?;
                Some(PaperDisturbance {
                    onset_s,
                    scale,
                    slow: Oscillator::new(0.01 * PI, 0.0),
                    mid: Oscillator::new(2.0, 0.0),
                    fast: Oscillator::new(50.0 * PI, 0.0),
                })
            }
        };
        let (a_per_s, b_rad_s2_per_u) = (
            p.a0_per_s * p.j0_kg_m2 / j_kg_m2,
            p.b0_rad_s2_per_u * p.j0_kg_m2 / j_kg_m2,
        );
        Ok(Self {
            a_per_s,
            b_rad_s2_per_u,
            base_a_per_s: a_per_s,
            base_b_rad_s2_per_u: b_rad_s2_per_u,
            sat: Sat {
                phi_max: p.phi_max,
                shape: p.saturation,
            },
            disturbance,
            rng: Stream::new(seed, axis, Purpose::ReferenceDisturbance),
        })
    }

    fn set_half_step(&mut self, half_h_s: f64) {
        if let Some(d) = &mut self.disturbance {
            for o in d.oscillators() {
                o.set_half_step(half_h_s);
            }
        }
    }

    /// One period: draws `r_k` (always, so the stream does not depend on the onset), then
    /// N RK4 sub-steps of `theta' = omega`, `omega' = -A omega + B Phi(u_k) + delta(t)`,
    /// each followed by the hard stop. Returns the status bits.
    fn step(&mut self, st: &mut State, n0: u64, u: f64, g: &Grid, limit_rad: Option<f64>) -> u32 {
        let r_k = self.rng.uniform01();
        let a = self.a_per_s;
        let b_phi = self.b_rad_s2_per_u * self.sat.apply(u);
        let (h, hh) = (g.h_s, g.half_h_s);
        let h6 = h / 6.0;
        let mut dist = self.disturbance.as_mut();
        let mut at_stop = false;

        // delta at the half-step n (the oscillators, if any, are at n).
        if let Some(d) = dist.as_deref_mut() {
            for o in d.oscillators() {
                o.seed(g.time_s(n0));
            }
        }
        let delta_at = |d: &Option<&mut PaperDisturbance>, n: u64, side: Side| match d {
            Some(d) => d.delta_rad_s2(g.time_s(n), r_k, side, g.tol_s),
            None => 0.0,
        };
        let advance = |d: &mut Option<&mut PaperDisturbance>| {
            if let Some(d) = d.as_deref_mut() {
                for o in d.oscillators() {
                    o.advance();
                }
            }
        };

        for j in 0..u64::from(g.substeps) {
            let n = n0 + 2 * j;
            let d_start = delta_at(&dist, n, Side::Right);
            advance(&mut dist);
            let d_mid = delta_at(&dist, n + 1, Side::Right);
            advance(&mut dist);
            let d_end = delta_at(&dist, n + 2, Side::Left);

            let (th, w) = (st.theta_rad, st.omega_rad_s);
            let k1t = w;
            let k1w = -a * w + b_phi + d_start;
            let k2t = w + hh * k1w;
            let k2w = -a * k2t + b_phi + d_mid;
            let k3t = w + hh * k2w;
            let k3w = -a * k3t + b_phi + d_mid;
            let k4t = w + h * k3w;
            let k4w = -a * k4t + b_phi + d_end;
            st.theta_rad = th + h6 * (k1t + 2.0 * k2t + 2.0 * k3t + k4t);
            st.omega_rad_s = w + h6 * (k1w + 2.0 * k2w + 2.0 * k3w + k4w);
            at_stop = hard_stop(st, limit_rad);
        }

        let mut bits = 0;
        if at_stop {
            bits |= status::AT_STOP;
        }
        if u.abs() >= self.sat.phi_max {
            bits |= status::SATURATED;
        }
        bits
    }
}

// ---------------------------------------------------------------------------------------------
// Physical plant (spec section 10)
// ---------------------------------------------------------------------------------------------

/// How `Phi(u)` reaches the armature.
#[derive(Debug, Clone, Copy)]
enum DriveModel {
    /// `L i' = V - R i - Ke w_rel`, `V = Phi(u)`; `inv_l_per_h = 1/L`.
    VoltageInductive { inv_l_per_h: f64 },
    /// `L = 0`: `i = (V - Ke w_rel) / R` (algebraic).
    VoltageResistive,
    /// `i' = 2 pi f_bw (i_ref - i)`, `i_ref = clamp(Gi Phi(u), +/-i_max)`.
    Current {
        gain_a_per_u: f64,
        /// `2 pi f_bw`, 1/s.
        pole_per_s: f64,
    },
}

/// A step or a pulse of Td: `torque` on `[start, end)` (`end = inf` for a step).
#[derive(Debug, Clone, Copy)]
struct TdWindow {
    start_s: f64,
    end_s: f64,
    torque_nm: f64,
}

/// A sine of Td: `amplitude sin(2 pi f t + phi)`.
#[derive(Debug, Clone, Copy)]
struct TdSine {
    amplitude_nm: f64,
    osc: Oscillator,
}

/// Carrier motion: `w_b = W sin(2 pi f t)`, `w_b' = W 2 pi f cos(2 pi f t)`,
/// `a_b = a sin(2 pi f t)`.
#[derive(Debug, Clone, Copy)]
struct Base {
    /// W, rad/s.
    rate_amplitude_rad_s: f64,
    /// a, m/s^2.
    accel_amplitude_m_s2: f64,
    osc: Oscillator,
}

/// The exogenous inputs at one stage time.
#[derive(Debug, Clone, Copy, Default)]
struct PhysExo {
    /// Td, N m.
    td_nm: f64,
    /// w_b, rad/s.
    w_base_rad_s: f64,
    /// w_b', rad/s^2.
    wdot_base_rad_s2: f64,
    /// a_b, m/s^2.
    a_base_m_s2: f64,
}

/// The drive variants of [`PhysicalModel::substep`]: `L i' = V - R i - Ke w_rel`,
/// `i = (V - Ke w_rel) / R` (L = 0), and the current loop.
const DRIVE_INDUCTIVE: u8 = 0;
const DRIVE_RESISTIVE: u8 = 1;
const DRIVE_CURRENT: u8 = 2;

/// The Td sine variants of [`PhysicalModel::substep`]: none, one (carried in
/// [`PeriodInputs::sine`]), several (the model's oscillators).
const SINES_NONE: u8 = 0;
const SINES_ONE: u8 = 1;
const SINES_MANY: u8 = 2;

/// One RK4 stage of a physical axis, monomorphised for its model's variants.
type StageFn = fn(&mut PhysicalModel, &mut State, &mut PeriodInputs, u64, &Grid, Option<f64>);

/// What a physical axis holds over one period, and the sub-step start it expands Tg around.
#[derive(Debug, Clone, Copy)]
struct PeriodInputs {
    /// u_k.
    u: f64,
    /// The drive input: `Phi(u_k)` (voltage) or `i_ref = clamp(Gi Phi(u_k))` (current loop).
    v: f64,
    /// `1/L` (inductive voltage drive) or `2 pi f_bw` (current loop).
    drive_k: f64,
    /// `|Gi Phi(u_k)| >= i_max` (current loop).
    ref_at_limit: bool,
    /// The sum of the steps and pulses of Td if it is constant over the period.
    td_windows: Option<f64>,
    /// theta at the sub-step start, rad.
    th0: f64,
    /// `th0 + phase`, rad.
    th0p: f64,
    /// `sin(th0 + phase)`.
    s0: f64,
    /// `cos(th0 + phase)`.
    c0: f64,
    /// The base motion and its oscillator over the period (zero without base motion).
    base: Base,
    /// `W 2 pi f`, rad/s^2.
    base_wdot_amplitude: f64,
    /// The Td sine and its oscillator over the period when there is exactly one.
    sine: TdSine,
    /// The axis is at a hard stop after the last sub-step.
    at_stop: bool,
    /// The friction is in its stick state after the last sub-step.
    stuck: bool,
    /// The x0 of the current sub-step.
    x0: [f64; 3],
    /// The input of the next stage.
    x: [f64; 3],
    /// The slopes k1..k3 of the current sub-step.
    k: [[f64; 3]; 3],
    /// The inputs at `t`, `t + h/2`, `t + h` of the current sub-step.
    e: [PhysExo; 3],
    /// The four stages of a sub-step of this model, then the whole sub-step.
    stages: [StageFn; 5],
}

/// The physical axis of spec section 10:
///
/// ```text
/// J omega' = Kt i - Tf - Tg - Td + m lc a_b
/// L i'     = Phi(u) - R i - Ke (omega - w_b)          (voltage drive), or
/// i'       = 2 pi f_bw (clamp(Gi Phi(u), +/-i_max) - i)   (current loop)
/// ```
///
/// Sign convention of the base acceleration: `a_b` is the component of the carrier's
/// linear acceleration reaction that produces a positive torque on the imbalance arm, so it
/// enters the balance as `+ m lc a_b` (spec section 10.3: "base acceleration adds m lc a_base").
#[derive(Debug, Clone)]
struct PhysicalModel {
    /// J, kg m^2.
    j_kg_m2: f64,
    inv_j: f64,
    /// J and the friction as configured, before any [`AxisModifiers`].
    base_j_kg_m2: f64,
    base_friction: FrictionParams,
    sat: Sat,
    drive: DriveModel,
    r_ohm: f64,
    kt_nm_per_a: f64,
    ke_v_s_per_rad: f64,
    i_max_a: f64,
    friction: FrictionParams,
    /// `1 / ws`, s/rad.
    inv_stribeck_s_per_rad: f64,
    /// Tg = `tg_gain_nm sin(theta + tg_phase_rad)`.
    tg_gain_nm: f64,
    tg_phase_rad: f64,
    /// m lc, kg m (for `m lc a_b`).
    m_lc_kg_m: f64,
    /// The steps and pulses of Td, in scenario order.
    td_windows: Vec<TdWindow>,
    /// The sines of Td, in scenario order.
    td_sines: Vec<TdSine>,
    base: Option<Base>,
    /// The friction is in its stick state.
    stuck: bool,
}

impl PhysicalModel {
    fn new(axis: Axis, p: &PhysicalPlantParams, dj: f64) -> Result<Self, PlantError> {
        let c = Check(axis);
        c.positive("dynamics.physical.j0_kg_m2", p.j0_kg_m2)?;
        let j_kg_m2 = p.j0_kg_m2 * (1.0 + dj);
        if !(j_kg_m2 > 0.0 && j_kg_m2.is_finite()) {
            return Err(PlantError::InertiaDeviation(dj));
        }
        let m: &MotorParams = &p.motor;
        c.positive("dynamics.physical.motor.resistance_ohm", m.resistance_ohm)?;
        c.non_negative("dynamics.physical.motor.inductance_h", m.inductance_h)?;
        c.finite("dynamics.physical.motor.kt_nm_per_a", m.kt_nm_per_a)?;
        c.non_negative("dynamics.physical.motor.ke_v_s_per_rad", m.ke_v_s_per_rad)?;
        c.positive("dynamics.physical.motor.current_limit_a", m.current_limit_a)?;
        c.positive("dynamics.physical.motor.phi_max", m.phi_max)?;
        let drive = match m.drive {
            Drive::Voltage if m.inductance_h > 0.0 => DriveModel::VoltageInductive {
                inv_l_per_h: 1.0 / m.inductance_h,
            },
            Drive::Voltage => DriveModel::VoltageResistive,
            Drive::Current {
                gain_a_per_u,
                bandwidth_hz,
            } => {
                c.finite(
                    "dynamics.physical.motor.drive.current.gain_a_per_u",
                    gain_a_per_u,
                )?;
                c.positive(
                    "dynamics.physical.motor.drive.current.bandwidth_hz",
                    bandwidth_hz,
                )?;
                DriveModel::Current {
                    gain_a_per_u,
                    pole_per_s: 2.0 * PI * bandwidth_hz,
                }
            }
        };

        let f = &p.friction;
        c.non_negative("dynamics.physical.friction.coulomb_nm", f.coulomb_nm)?;
        if !(f.static_nm >= f.coulomb_nm && f.static_nm.is_finite()) {
            return Err(param_err(
                axis,
                "dynamics.physical.friction.static_nm",
                ">= dynamics.friction.coulomb_nm and finite",
                f.static_nm,
            ));
        }
        c.positive(
            "dynamics.physical.friction.stribeck_rad_s",
            f.stribeck_rad_s,
        )?;
        c.non_negative(
            "dynamics.physical.friction.viscous_nm_s_per_rad",
            f.viscous_nm_s_per_rad,
        )?;
        c.non_negative(
            "dynamics.physical.friction.stick_band_rad_s",
            f.stick_band_rad_s,
        )?;

        let (tg_gain_nm, tg_phase_rad, m_lc_kg_m) = match p.imbalance {
            Imbalance::None => (0.0, 0.0, 0.0),
            Imbalance::TiltedAzimuth {
                m_lc_kg_m,
                gamma_base_deg,
                theta0_deg,
            } => {
                c.finite(
                    "dynamics.physical.imbalance.tilted_azimuth.m_lc_kg_m",
                    m_lc_kg_m,
                )?;
                c.finite(
                    "dynamics.physical.imbalance.tilted_azimuth.gamma_base_deg",
                    gamma_base_deg,
                )?;
                c.finite(
                    "dynamics.physical.imbalance.tilted_azimuth.theta0_deg",
                    theta0_deg,
                )?;
                (
                    m_lc_kg_m * STANDARD_GRAVITY_M_S2 * libm::sin(gamma_base_deg.to_radians()),
                    -theta0_deg.to_radians(),
                    m_lc_kg_m,
                )
            }
            Imbalance::Pitch { m_lc_kg_m } => {
                c.finite("dynamics.physical.imbalance.pitch.m_lc_kg_m", m_lc_kg_m)?;
                // cos(theta) = sin(theta + pi/2).
                (m_lc_kg_m * STANDARD_GRAVITY_M_S2, FRAC_PI_2, m_lc_kg_m)
            }
        };

        let mut td_windows = Vec::new();
        let mut td_sines = Vec::new();
        for (i, d) in p.disturbances.iter().enumerate() {
            let f = |kind: &str, name: &str| {
                format!("dynamics.physical.disturbances[{i}].{kind}.{name}")
            };
            match *d {
                TorqueDisturbance::Step { start_s, torque_nm } => {
                    c.finite(f("step", "start_s"), start_s)?;
                    c.finite(f("step", "torque_nm"), torque_nm)?;
                    td_windows.push(TdWindow {
                        start_s,
                        end_s: f64::INFINITY,
                        torque_nm,
                    });
                }
                TorqueDisturbance::Sine {
                    amplitude_nm,
                    freq_hz,
                    phase_rad,
                } => {
                    c.finite(f("sine", "amplitude_nm"), amplitude_nm)?;
                    c.non_negative(f("sine", "freq_hz"), freq_hz)?;
                    c.finite(f("sine", "phase_rad"), phase_rad)?;
                    td_sines.push(TdSine {
                        amplitude_nm,
                        osc: Oscillator::new(2.0 * PI * freq_hz, phase_rad),
                    });
                }
                TorqueDisturbance::Pulse {
                    start_s,
                    duration_s,
                    torque_nm,
                } => {
                    c.finite(f("pulse", "start_s"), start_s)?;
                    c.non_negative(f("pulse", "duration_s"), duration_s)?;
                    c.finite(f("pulse", "torque_nm"), torque_nm)?;
                    td_windows.push(TdWindow {
                        start_s,
                        end_s: start_s + duration_s,
                        torque_nm,
                    });
                }
            }
        }

        let base = match p.base_motion {
            None => None,
            Some(BaseMotion {
                rate_amplitude_dps,
                freq_hz,
                accel_amplitude_m_s2,
            }) => {
                c.finite(
                    "dynamics.physical.base_motion.rate_amplitude_dps",
                    rate_amplitude_dps,
                )?;
                c.non_negative("dynamics.physical.base_motion.freq_hz", freq_hz)?;
                c.finite(
                    "dynamics.physical.base_motion.accel_amplitude_m_s2",
                    accel_amplitude_m_s2,
                )?;
                Some(Base {
                    rate_amplitude_rad_s: rate_amplitude_dps.to_radians(),
                    accel_amplitude_m_s2,
                    osc: Oscillator::new(2.0 * PI * freq_hz, 0.0),
                })
            }
        };

        let mut model = Self {
            j_kg_m2,
            inv_j: 1.0 / j_kg_m2,
            base_j_kg_m2: j_kg_m2,
            base_friction: *f,
            sat: Sat {
                phi_max: m.phi_max,
                shape: m.saturation,
            },
            drive,
            r_ohm: m.resistance_ohm,
            kt_nm_per_a: m.kt_nm_per_a,
            ke_v_s_per_rad: m.ke_v_s_per_rad,
            i_max_a: m.current_limit_a,
            friction: *f,
            inv_stribeck_s_per_rad: 1.0 / f.stribeck_rad_s,
            tg_gain_nm,
            tg_phase_rad,
            m_lc_kg_m,
            td_windows,
            td_sines,
            base,
            stuck: false,
        };
        model.seed(0.0);
        Ok(model)
    }

    fn set_half_step(&mut self, half_h_s: f64) {
        for d in &mut self.td_sines {
            d.osc.set_half_step(half_h_s);
        }
        if let Some(b) = &mut self.base {
            b.osc.set_half_step(half_h_s);
        }
    }

    /// Puts every oscillator at `t`.
    fn seed(&mut self, t_s: f64) {
        for d in &mut self.td_sines {
            d.osc.seed(t_s);
        }
        if let Some(b) = &mut self.base {
            b.osc.seed(t_s);
        }
    }

    /// The sum of the steps and pulses of Td at `t`, from `side`.
    #[inline(always)]
    fn td_windows_nm(&self, t_s: f64, side: Side, tol_s: f64) -> f64 {
        let mut td_nm = 0.0;
        for w in &self.td_windows {
            td_nm += if in_window(t_s, w.start_s, w.end_s, side, tol_s) {
                w.torque_nm
            } else {
                0.0
            };
        }
        td_nm
    }

    /// The sum of the sines of Td (the oscillators must be at the stage time).
    #[inline(always)]
    fn td_sines_nm(&self) -> f64 {
        let mut td_nm = 0.0;
        for d in &self.td_sines {
            td_nm += d.amplitude_nm * d.osc.sin;
        }
        td_nm
    }

    /// The sum of the steps and pulses of Td if it is the same at every stage time of the
    /// period `[t_first, t_last]` (no window edge within a sub-step of it), else `None`.
    fn td_windows_constant_nm(&self, t_first_s: f64, t_last_s: f64, g: &Grid) -> Option<f64> {
        let away = |e: f64| e < t_first_s - g.h_s || e > t_last_s + g.h_s;
        if self
            .td_windows
            .iter()
            .all(|w| away(w.start_s) && (w.end_s == f64::INFINITY || away(w.end_s)))
        {
            Some(self.td_windows_nm(t_first_s, Side::Right, g.tol_s))
        } else {
            None
        }
    }

    /// The inputs at a stage time with the given Td (the oscillators must be at that time):
    /// `w_b = W sin(2 pi f t)`, `w_b' = 2 pi f W cos(2 pi f t)`, `a_b = a sin(2 pi f t)`.
    #[inline(always)]
    fn exo_with_td(&self, td_nm: f64) -> PhysExo {
        let mut e = PhysExo {
            td_nm,
            ..PhysExo::default()
        };
        if let Some(b) = &self.base {
            e.w_base_rad_s = b.rate_amplitude_rad_s * b.osc.sin;
            e.wdot_base_rad_s2 = b.rate_amplitude_rad_s * b.osc.omega_rad_s * b.osc.cos;
            e.a_base_m_s2 = b.accel_amplitude_m_s2 * b.osc.sin;
        }
        e
    }

    /// The inputs at `t` (the oscillators must be at `t`; steps and pulses from `side`):
    /// `Td = (sum of steps and pulses) + (sum of sines)`, and the base motion.
    #[inline(always)]
    fn exo(&self, t_s: f64, side: Side, tol_s: f64) -> PhysExo {
        self.exo_with_td(self.td_windows_nm(t_s, side, tol_s) + self.td_sines_nm())
    }

    /// The torque the friction must supply to hold the relative rate constant:
    /// `net = Kt i - Tg - Td + m lc a_b - J w_b'` (with no base motion, `Kt i - Tg - Td`).
    #[inline(always)]
    fn net_torque_nm(&self, i_a: f64, tg_nm: f64, e: &PhysExo) -> f64 {
        self.kt_nm_per_a * i_a - tg_nm - e.td_nm + self.m_lc_kg_m * e.a_base_m_s2
            - self.j_kg_m2 * e.wdot_base_rad_s2
    }

    /// Friction torque on the relative rate `w = omega - w_b` (spec section 10.2):
    /// slip `|w| > w_z`: `Tf = [Tc + (Ts - Tc) exp(-(w/ws)^2)] sgn(w) + bv w`;
    /// stick `|w| <= w_z` (Karnopp): `Tf = clip(net, -Ts, Ts)`, so the relative acceleration
    /// is 0 while `|net| <= Ts`.
    #[inline(always)]
    fn friction_nm(&self, w_rel_rad_s: f64, net_nm: f64) -> f64 {
        let f = &self.friction;
        if w_rel_rad_s.abs() <= f.stick_band_rad_s {
            net_nm.clamp(-f.static_nm, f.static_nm)
        } else {
            let x = w_rel_rad_s * self.inv_stribeck_s_per_rad;
            let x2 = x * x;
            let stribeck = if x2 < STRIBECK_CUTOFF_X2 {
                (f.static_nm - f.coulomb_nm) * libm::exp(-x2)
            } else {
                0.0
            };
            (f.coulomb_nm + stribeck).copysign(w_rel_rad_s) + f.viscous_nm_s_per_rad * w_rel_rad_s
        }
    }

    /// The armature current and its derivative for the drive `D` (a `DRIVE_*` constant;
    /// the same as [`PhysicalModel::current`] with the drive resolved once per period).
    #[inline(always)]
    fn current_k<const D: u8>(&self, p: &PeriodInputs, i_state_a: f64, w_rel: f64) -> (f64, f64) {
        let lim = self.i_max_a;
        match D {
            DRIVE_INDUCTIVE => {
                let i = i_state_a.clamp(-lim, lim);
                (
                    i,
                    (p.v - self.r_ohm * i - self.ke_v_s_per_rad * w_rel) * p.drive_k,
                )
            }
            DRIVE_RESISTIVE => (
                ((p.v - self.ke_v_s_per_rad * w_rel) / self.r_ohm).clamp(-lim, lim),
                0.0,
            ),
            _ => (i_state_a.clamp(-lim, lim), p.drive_k * (p.v - i_state_a)),
        }
    }

    /// `x' = f(t, x)` for `x = (theta, omega, i)`:
    /// `theta' = omega`, `omega' = (Kt i - Tg - Td + m lc a_b - Tf) / J`, `i'` per the drive.
    /// `Tg = K sin(theta + phase)` is expanded around the sub-step start `theta0`, with
    /// `(s0, c0) = sin_cos(theta0 + phase)` and `th0p = theta0 + phase`; `FIRST` is the stage
    /// at the sub-step start (`theta = theta0`, so `sin(theta + phase) = s0`).
    /// `TG`: an imbalance (`K != 0`); `BASE`: base motion (without it `w_b = w_b' = a_b = 0`
    /// and their terms are skipped); `D`: the drive.
    #[inline(always)]
    fn deriv<const FIRST: bool, const TG: bool, const BASE: bool, const D: u8>(
        &self,
        x: [f64; 3],
        e: &PhysExo,
        p: &PeriodInputs,
    ) -> [f64; 3] {
        let w_rel = if BASE { x[1] - e.w_base_rad_s } else { x[1] };
        let (i, di) = self.current_k::<D>(p, x[2], w_rel);
        let mut t_drive = self.kt_nm_per_a * i;
        if TG {
            // At `d = 0` the expansion is `s0 * 1 + c0 * 0 = s0` (a stuck axis; the first stage).
            let d = x[0] - p.th0;
            let sin = if FIRST || d == 0.0 {
                p.s0
            } else {
                sin_offset(p.th0p, p.s0, p.c0, d)
            };
            t_drive -= self.tg_gain_nm * sin;
        }
        t_drive -= e.td_nm;
        let mut net = t_drive;
        if BASE {
            t_drive += self.m_lc_kg_m * e.a_base_m_s2;
            net = t_drive - self.j_kg_m2 * e.wdot_base_rad_s2;
        }
        let tf = self.friction_nm(w_rel, net);
        [x[1], (t_drive - tf) * self.inv_j, di]
    }

    /// The inputs at one stage time (the oscillators at it), Td windows from `side`.
    #[inline(always)]
    fn stage_exo_at<const BASE: bool, const SINES: u8>(
        &self,
        p: &PeriodInputs,
        n: u64,
        side: Side,
        g: &Grid,
    ) -> PhysExo {
        let windows = match p.td_windows {
            Some(w) => w,
            None => self.td_windows_nm(g.time_s(n), side, g.tol_s),
        };
        // The sum of the sines starts at 0.0 (as in `td_sines_nm`); `windows` is never -0.
        let td_nm = match SINES {
            SINES_NONE => windows,
            SINES_ONE => windows + p.sine.amplitude_nm * p.sine.osc.sin,
            _ => windows + self.td_sines_nm(),
        };
        let mut e = PhysExo {
            td_nm,
            ..PhysExo::default()
        };
        if BASE {
            let b = &p.base;
            e.w_base_rad_s = b.rate_amplitude_rad_s * b.osc.sin;
            e.wdot_base_rad_s2 = p.base_wdot_amplitude * b.osc.cos;
            e.a_base_m_s2 = b.accel_amplitude_m_s2 * b.osc.sin;
        }
        e
    }

    /// Moves the oscillators of Td and of the base by `h/2`.
    #[inline(always)]
    fn advance_k<const BASE: bool, const SINES: u8>(&mut self, p: &mut PeriodInputs) {
        match SINES {
            SINES_NONE => {}
            SINES_ONE => p.sine.osc.advance(),
            _ => {
                for d in &mut self.td_sines {
                    d.osc.advance();
                }
            }
        }
        if BASE {
            p.base.osc.advance();
        }
    }

    /// The start of a period: `Phi(u_k)` and the drive input held over it, the oscillators
    /// seeded at `t_k`, the Td windows if they are constant over the period, and the variant
    /// of the sub-step for this axis's model.
    fn begin_period(&mut self, st: &State, n0: u64, u: f64, g: &Grid) -> PeriodInputs {
        let phi = self.sat.apply(u);
        let mut ref_at_limit = false;
        let (v, drive_k) = match self.drive {
            DriveModel::Current {
                gain_a_per_u,
                pole_per_s,
            } => {
                let i_ref = gain_a_per_u * phi;
                ref_at_limit = i_ref.abs() >= self.i_max_a;
                (i_ref.clamp(-self.i_max_a, self.i_max_a), pole_per_s)
            }
            DriveModel::VoltageInductive { inv_l_per_h } => (phi, inv_l_per_h),
            DriveModel::VoltageResistive => (phi, 0.0),
        };
        self.seed(g.time_s(n0));
        let td_windows =
            self.td_windows_constant_nm(g.time_s(n0), g.time_s(n0 + 2 * u64::from(g.substeps)), g);
        let (s0, c0) = libm::sincos(st.theta_rad + self.tg_phase_rad);
        let idle = Oscillator::new(0.0, 0.0);
        let base = self.base.unwrap_or(Base {
            rate_amplitude_rad_s: 0.0,
            accel_amplitude_m_s2: 0.0,
            osc: idle,
        });
        let sine = match self.td_sines.as_slice() {
            [s] => *s,
            _ => TdSine {
                amplitude_nm: 0.0,
                osc: idle,
            },
        };
        PeriodInputs {
            u,
            v,
            drive_k,
            ref_at_limit,
            td_windows,
            th0: st.theta_rad,
            th0p: st.theta_rad + self.tg_phase_rad,
            s0,
            c0,
            base,
            base_wdot_amplitude: base.rate_amplitude_rad_s * base.osc.omega_rad_s,
            sine,
            at_stop: false,
            stuck: self.stuck,
            x0: [0.0; 3],
            x: [0.0; 3],
            k: [[0.0; 3]; 3],
            e: [PhysExo::default(); 3],
            stages: self.pick_stages(),
        }
    }

    /// The sub-step monomorphised for this model's imbalance, base motion, Td sines and drive.
    fn pick_stages(&self) -> [StageFn; 5] {
        fn d<const TG: bool, const BASE: bool, const SINES: u8>(m: &PhysicalModel) -> [StageFn; 5] {
            match m.drive {
                DriveModel::VoltageInductive { .. } => [
                    PhysicalModel::stage::<0, TG, BASE, SINES, DRIVE_INDUCTIVE>,
                    PhysicalModel::stage::<1, TG, BASE, SINES, DRIVE_INDUCTIVE>,
                    PhysicalModel::stage::<2, TG, BASE, SINES, DRIVE_INDUCTIVE>,
                    PhysicalModel::stage::<3, TG, BASE, SINES, DRIVE_INDUCTIVE>,
                    PhysicalModel::substep::<TG, BASE, SINES, DRIVE_INDUCTIVE>,
                ],
                DriveModel::VoltageResistive => [
                    PhysicalModel::stage::<0, TG, BASE, SINES, DRIVE_RESISTIVE>,
                    PhysicalModel::stage::<1, TG, BASE, SINES, DRIVE_RESISTIVE>,
                    PhysicalModel::stage::<2, TG, BASE, SINES, DRIVE_RESISTIVE>,
                    PhysicalModel::stage::<3, TG, BASE, SINES, DRIVE_RESISTIVE>,
                    PhysicalModel::substep::<TG, BASE, SINES, DRIVE_RESISTIVE>,
                ],
                DriveModel::Current { .. } => [
                    PhysicalModel::stage::<0, TG, BASE, SINES, DRIVE_CURRENT>,
                    PhysicalModel::stage::<1, TG, BASE, SINES, DRIVE_CURRENT>,
                    PhysicalModel::stage::<2, TG, BASE, SINES, DRIVE_CURRENT>,
                    PhysicalModel::stage::<3, TG, BASE, SINES, DRIVE_CURRENT>,
                    PhysicalModel::substep::<TG, BASE, SINES, DRIVE_CURRENT>,
                ],
            }
        }
        fn s<const TG: bool, const BASE: bool>(m: &PhysicalModel) -> [StageFn; 5] {
            match m.td_sines.len() {
                0 => d::<TG, BASE, SINES_NONE>(m),
                1 => d::<TG, BASE, SINES_ONE>(m),
                _ => d::<TG, BASE, SINES_MANY>(m),
            }
        }
        match (self.tg_gain_nm != 0.0, self.base.is_some()) {
            (true, true) => s::<true, true>(self),
            (true, false) => s::<true, false>(self),
            (false, true) => s::<false, true>(self),
            (false, false) => s::<false, false>(self),
        }
    }

    /// Stage `S` (0..=3) of the RK4 sub-step from the half step `n`; stage 3 ends the
    /// sub-step: clamp `|i| <= i_max`; hard stop; stick: if `|w_rel| <= w_z` (or `w_rel`
    /// changed sign during the sub-step) and `|net| <= Ts`, snap `omega = w_b` (w_rel = 0
    /// exactly) and mark the axis stuck. The stage inputs and slopes are carried in `p`.
    /// The other const parameters are those of [`PhysicalModel::deriv`] and
    /// [`Self::advance_k`]. The stages are separate calls so that the stages of several axes
    /// can be interleaved (see [`run_lanes`]).
    #[inline(always)]
    fn stage<const S: u8, const TG: bool, const BASE: bool, const SINES: u8, const D: u8>(
        &mut self,
        st: &mut State,
        p: &mut PeriodInputs,
        n: u64,
        g: &Grid,
        limit_rad: Option<f64>,
    ) {
        let (h, hh) = (g.h_s, g.half_h_s);
        match S {
            0 => {
                p.e[0] = self.stage_exo_at::<BASE, SINES>(p, n, Side::Right, g);
                self.advance_k::<BASE, SINES>(p);
                p.e[1] = self.stage_exo_at::<BASE, SINES>(p, n + 1, Side::Right, g);
                self.advance_k::<BASE, SINES>(p);
                p.e[2] = self.stage_exo_at::<BASE, SINES>(p, n + 2, Side::Left, g);
                let x0 = [st.theta_rad, st.omega_rad_s, st.current_a];
                p.x0 = x0;
                p.th0 = x0[0];
                p.th0p = x0[0] + self.tg_phase_rad;
                let k1 = self.deriv::<true, TG, BASE, D>(x0, &p.e[0], p);
                p.k[0] = k1;
                p.x = [x0[0] + hh * k1[0], x0[1] + hh * k1[1], x0[2] + hh * k1[2]];
            }
            1 => {
                let x0 = p.x0;
                let k2 = self.deriv::<false, TG, BASE, D>(p.x, &p.e[1], p);
                p.k[1] = k2;
                p.x = [x0[0] + hh * k2[0], x0[1] + hh * k2[1], x0[2] + hh * k2[2]];
            }
            2 => {
                let x0 = p.x0;
                let k3 = self.deriv::<false, TG, BASE, D>(p.x, &p.e[1], p);
                p.k[2] = k3;
                p.x = [x0[0] + h * k3[0], x0[1] + h * k3[1], x0[2] + h * k3[2]];
            }
            _ => {
                let k4 = self.deriv::<false, TG, BASE, D>(p.x, &p.e[2], p);
                self.end_substep::<TG, BASE, D>(st, p, k4, h / 6.0, limit_rad);
            }
        }
    }

    /// A whole sub-step: the four stages of [`Self::stage`] in one call (one axis alone).
    fn substep<const TG: bool, const BASE: bool, const SINES: u8, const D: u8>(
        &mut self,
        st: &mut State,
        p: &mut PeriodInputs,
        n: u64,
        g: &Grid,
        limit_rad: Option<f64>,
    ) {
        self.stage::<0, TG, BASE, SINES, D>(st, p, n, g, limit_rad);
        self.stage::<1, TG, BASE, SINES, D>(st, p, n, g, limit_rad);
        self.stage::<2, TG, BASE, SINES, D>(st, p, n, g, limit_rad);
        self.stage::<3, TG, BASE, SINES, D>(st, p, n, g, limit_rad);
    }

    /// The RK4 update from the slopes `p.k` and `k4`, then the current clamp, the hard stop
    /// and the stick check of [`Self::stage`].
    #[inline(always)]
    fn end_substep<const TG: bool, const BASE: bool, const D: u8>(
        &mut self,
        st: &mut State,
        p: &mut PeriodInputs,
        k4: [f64; 3],
        h6: f64,
        limit_rad: Option<f64>,
    ) {
        let lim = self.i_max_a;
        let (x0, [k1, k2, k3]) = (p.x0, p.k);
        let [e_start, _, e_end] = p.e;
        let th0 = x0[0];
        let w_rel_start = if BASE {
            x0[1] - e_start.w_base_rad_s
        } else {
            x0[1]
        };

        st.theta_rad = x0[0] + h6 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]);
        st.omega_rad_s = x0[1] + h6 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]);
        st.current_a = (x0[2] + h6 * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2])).clamp(-lim, lim);
        p.at_stop = hard_stop(st, limit_rad);

        // Stick check at the end of the sub-step. sin_cos(theta + phase) is carried from the
        // sub-step start by the rotation of sin_cos_offset (exact sin_cos once a period).
        let mut tg = 0.0;
        if TG {
            // theta unchanged (a stuck axis): the rotation by 0 is the identity.
            let d = st.theta_rad - th0;
            if d != 0.0 {
                (p.s0, p.c0) = sin_cos_offset(p.th0p, p.s0, p.c0, d);
            }
            tg = self.tg_gain_nm * p.s0;
        }
        let w_rel = if BASE {
            st.omega_rad_s - e_end.w_base_rad_s
        } else {
            st.omega_rad_s
        };
        if D == DRIVE_RESISTIVE {
            st.current_a = self.current_k::<D>(p, 0.0, w_rel).0;
        }
        // net = Kt i - Tg - Td + m lc a_b - J w_b'.
        let mut net = self.kt_nm_per_a * st.current_a - tg - e_end.td_nm;
        if BASE {
            net = net + self.m_lc_kg_m * e_end.a_base_m_s2 - self.j_kg_m2 * e_end.wdot_base_rad_s2;
        }
        p.stuck = (w_rel.abs() <= self.friction.stick_band_rad_s || w_rel * w_rel_start < 0.0)
            && net.abs() <= self.friction.static_nm;
        if p.stuck {
            st.omega_rad_s = if BASE { e_end.w_base_rad_s } else { 0.0 };
            if D == DRIVE_RESISTIVE {
                st.current_a = self.current_k::<D>(p, 0.0, 0.0).0;
            }
        }
    }

    /// The status bits at the end of a period (and the stick state kept for the next one).
    fn end_period(&mut self, st: &State, p: &PeriodInputs) -> u32 {
        self.stuck = p.stuck;
        let mut bits = 0;
        if p.at_stop {
            bits |= status::AT_STOP;
        }
        if self.stuck {
            bits |= status::STUCK;
        }
        if p.u.abs() >= self.sat.phi_max || p.ref_at_limit || st.current_a.abs() >= self.i_max_a {
            bits |= status::SATURATED;
        }
        bits
    }

    /// The stick state at `t = 0` with the axis at rest relative to the base and `i = 0`.
    fn initially_stuck(&self, st: &State) -> bool {
        let e = self.exo(0.0, Side::Right, 0.0);
        let w_rel = st.omega_rad_s - e.w_base_rad_s;
        let tg = self.tg_gain_nm * libm::sin(st.theta_rad + self.tg_phase_rad);
        w_rel.abs() <= self.friction.stick_band_rad_s
            && self.net_torque_nm(st.current_a, tg, &e).abs() <= self.friction.static_nm
    }
}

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
#[inline(always)]
fn run_lanes<const NL: usize>(mut lanes: [Lane<'_>; NL], n0: u64) {
    let substeps = lanes[0].g.substeps;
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
/// `substeps` RK4 steps of `h = Ts / substeps`, the sub-step j starting at `t = (k N + j) h`.
pub(crate) fn step_axes(
    axes: &mut [Option<AxisSim>; AXIS_COUNT],
    k: u64,
    u: [f64; AXIS_COUNT],
    substeps: u32,
) {
    let substeps = substeps.max(1);
    let n0 = 2 * k * u64::from(substeps);
    let mut lanes: [Option<Lane<'_>>; AXIS_COUNT] = [None, None, None];
    let mut count = 0;
    for (ax, &ui) in axes.iter_mut().zip(u.iter()) {
        let Some(a) = ax.as_mut() else {
            continue;
        };
        a.ensure_grid(substeps);
        let g = a.grid;
        match &mut a.model {
            Model::Reference(m) => {
                a.status = m.step(&mut a.state, n0, ui, &g, a.travel_limit_rad);
            }
            Model::Physical(m) => {
                let p = m.begin_period(&a.state, n0, ui, &g);
                lanes[count] = Some(Lane {
                    m,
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
    let mut it = lanes.into_iter().flatten();
    let mut next = || it.next().expect("lane");
    match count {
        0 => {}
        1 => run_lanes([next()], n0),
        2 => run_lanes([next(), next()], n0),
        _ => run_lanes([next(), next(), next()], n0),
    }
}

#[cfg(test)]
#[allow(clippy::disallowed_methods)] // expected values in std maths, with tolerances
mod tests {
    use super::*;

    fn reference(dj: f64) -> ReferenceModel {
        let p = ReferencePlantParams {
            a0_per_s: 0.5,
            b0_rad_s2_per_u: 25.0,
            j0_kg_m2: 0.255,
            phi_max: 28.0,
            saturation: Saturation::Tanh,
            disturbance: ReferenceDisturbance::None,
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
