//! The physical plant of spec section 10: the motor, the drive, friction, imbalance, the
//! carrier's motion and Td; its construction from the parameters here, its RK4 stages in
//! [`stages`].

use crate::params::{
    BaseMotion, Drive, FrictionParams, Imbalance, MotorParams, PhysicalIntegrator,
    PhysicalPlantParams, TorqueDisturbance,
};
use crate::{status, Axis, PlantError};
use std::f64::consts::{FRAC_PI_2, PI};

use super::*;

mod stages;

// ---------------------------------------------------------------------------------------------
// Physical plant (spec section 10)
// ---------------------------------------------------------------------------------------------

/// How `Phi(u)` reaches the armature.
#[derive(Debug, Clone, Copy)]
pub(in crate::dynamics) enum DriveModel {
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
pub(in crate::dynamics) struct TdWindow {
    pub(in crate::dynamics) start_s: f64,
    pub(in crate::dynamics) end_s: f64,
    pub(in crate::dynamics) torque_nm: f64,
}

/// A sine of Td: `amplitude sin(2 pi f t + phi)`.
#[derive(Debug, Clone, Copy)]
pub(in crate::dynamics) struct TdSine {
    pub(in crate::dynamics) amplitude_nm: f64,
    pub(in crate::dynamics) osc: Oscillator,
}

/// Carrier motion: `w_b = W sin(2 pi f t)`, `w_b' = W 2 pi f cos(2 pi f t)`,
/// `a_b = a sin(2 pi f t)`.
#[derive(Debug, Clone, Copy)]
pub(in crate::dynamics) struct Base {
    /// W, rad/s.
    pub(in crate::dynamics) rate_amplitude_rad_s: f64,
    /// a, m/s^2.
    pub(in crate::dynamics) accel_amplitude_m_s2: f64,
    pub(in crate::dynamics) osc: Oscillator,
}

/// The exogenous inputs at one stage time.
#[derive(Debug, Clone, Copy, Default)]
pub(in crate::dynamics) struct PhysExo {
    /// Td, N m.
    pub(in crate::dynamics) td_nm: f64,
    /// w_b, rad/s.
    pub(in crate::dynamics) w_base_rad_s: f64,
    /// w_b', rad/s^2.
    pub(in crate::dynamics) wdot_base_rad_s2: f64,
    /// a_b, m/s^2.
    pub(in crate::dynamics) a_base_m_s2: f64,
}

/// The drive variants of [`PhysicalModel::substep`]: `L i' = V - R i - Ke w_rel`,
/// `i = (V - Ke w_rel) / R` (L = 0), and the current loop.
pub(in crate::dynamics) const DRIVE_INDUCTIVE: u8 = 0;
pub(in crate::dynamics) const DRIVE_RESISTIVE: u8 = 1;
pub(in crate::dynamics) const DRIVE_CURRENT: u8 = 2;
/// The current loop solved in closed form over each sub-step ([`PhysicalIntegrator::Fast`]):
/// the stages read `i` at their times from [`PeriodInputs::i_exact`], its slope is 0.
pub(in crate::dynamics) const DRIVE_CURRENT_EXACT: u8 = 3;

/// The Td sine variants of [`PhysicalModel::substep`]: none, one (carried in
/// [`PeriodInputs::sine`]), several (the model's oscillators).
pub(in crate::dynamics) const SINES_NONE: u8 = 0;
pub(in crate::dynamics) const SINES_ONE: u8 = 1;
pub(in crate::dynamics) const SINES_MANY: u8 = 2;

/// One RK4 stage of a physical axis, monomorphised for its model's variants.
pub(in crate::dynamics) type StageFn =
    fn(&mut PhysicalModel, &mut State, &mut PeriodInputs, u64, &Grid, Option<f64>);

/// What a physical axis holds over one period, and the sub-step start it expands Tg around.
#[derive(Debug, Clone, Copy)]
pub(in crate::dynamics) struct PeriodInputs {
    /// u_k.
    pub(in crate::dynamics) u: f64,
    /// The drive input: `Phi(u_k)` (voltage) or `i_ref = clamp(Gi Phi(u_k))` (current loop).
    pub(in crate::dynamics) v: f64,
    /// `1/L` (inductive voltage drive) or `2 pi f_bw` (current loop).
    pub(in crate::dynamics) drive_k: f64,
    /// `|Gi Phi(u_k)| >= i_max` (current loop).
    pub(in crate::dynamics) ref_at_limit: bool,
    /// The sum of the steps and pulses of Td if it is constant over the period.
    pub(in crate::dynamics) td_windows: Option<f64>,
    /// theta at the sub-step start, rad.
    pub(in crate::dynamics) th0: f64,
    /// `th0 + phase`, rad.
    pub(in crate::dynamics) th0p: f64,
    /// `sin(th0 + phase)`.
    pub(in crate::dynamics) s0: f64,
    /// `cos(th0 + phase)`.
    pub(in crate::dynamics) c0: f64,
    /// The base motion and its oscillator over the period (zero without base motion).
    pub(in crate::dynamics) base: Base,
    /// `W 2 pi f`, rad/s^2.
    pub(in crate::dynamics) base_wdot_amplitude: f64,
    /// The Td sine and its oscillator over the period when there is exactly one.
    pub(in crate::dynamics) sine: TdSine,
    /// The axis is at a hard stop after the last sub-step.
    pub(in crate::dynamics) at_stop: bool,
    /// The friction is in its stick state after the last sub-step.
    pub(in crate::dynamics) stuck: bool,
    /// The x0 of the current sub-step.
    pub(in crate::dynamics) x0: [f64; 3],
    /// The input of the next stage.
    pub(in crate::dynamics) x: [f64; 3],
    /// `i(t0 + h/2)`, `i(t0 + h)` of the current sub-step ([`DRIVE_CURRENT_EXACT`]).
    pub(in crate::dynamics) i_exact: [f64; 2],
    /// The slopes k1..k3 of the current sub-step.
    pub(in crate::dynamics) k: [[f64; 3]; 3],
    /// The inputs at `t`, `t + h/2`, `t + h` of the current sub-step.
    pub(in crate::dynamics) e: [PhysExo; 3],
    /// The four stages of a sub-step of this model, then the whole sub-step.
    pub(in crate::dynamics) stages: [StageFn; 5],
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
pub(in crate::dynamics) struct PhysicalModel {
    /// J, kg m^2.
    pub(in crate::dynamics) j_kg_m2: f64,
    pub(in crate::dynamics) inv_j: f64,
    /// J and the friction as configured, before any [`AxisModifiers`].
    pub(in crate::dynamics) base_j_kg_m2: f64,
    pub(in crate::dynamics) base_friction: FrictionParams,
    pub(in crate::dynamics) sat: Sat,
    pub(in crate::dynamics) drive: DriveModel,
    pub(in crate::dynamics) r_ohm: f64,
    pub(in crate::dynamics) kt_nm_per_a: f64,
    pub(in crate::dynamics) ke_v_s_per_rad: f64,
    pub(in crate::dynamics) i_max_a: f64,
    pub(in crate::dynamics) friction: FrictionParams,
    /// `1 / ws`, s/rad.
    pub(in crate::dynamics) inv_stribeck_s_per_rad: f64,
    /// Tg = `tg_gain_nm sin(theta + tg_phase_rad)`.
    pub(in crate::dynamics) tg_gain_nm: f64,
    pub(in crate::dynamics) tg_phase_rad: f64,
    /// m lc, kg m (for `m lc a_b`).
    pub(in crate::dynamics) m_lc_kg_m: f64,
    /// The steps and pulses of Td, in scenario order.
    pub(in crate::dynamics) td_windows: Vec<TdWindow>,
    /// The sines of Td, in scenario order.
    pub(in crate::dynamics) td_sines: Vec<TdSine>,
    pub(in crate::dynamics) base: Option<Base>,
    /// The friction is in its stick state.
    pub(in crate::dynamics) stuck: bool,
    /// [`PhysicalIntegrator::Fast`]: a current loop in closed form, sub-steps of at most
    /// [`crate::params::FAST_STEP_NS`].
    pub(in crate::dynamics) fast: bool,
    /// `exp(-2 pi f_bw h/2)`, `exp(-2 pi f_bw h)` of the grid (a current loop; else 0).
    pub(in crate::dynamics) current_decay: [f64; 2],
}

impl PhysicalModel {
    pub(in crate::dynamics) fn new(
        axis: Axis,
        p: &PhysicalPlantParams,
        dj: f64,
    ) -> Result<Self, PlantError> {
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
            fast: p.integrator == PhysicalIntegrator::Fast,
            current_decay: [0.0; 2],
        };
        model.seed(0.0);
        Ok(model)
    }

    pub(in crate::dynamics) fn set_half_step(&mut self, half_h_s: f64) {
        if let DriveModel::Current { pole_per_s, .. } = self.drive {
            self.current_decay = [
                libm::exp(-pole_per_s * half_h_s),
                libm::exp(-pole_per_s * 2.0 * half_h_s),
            ];
        }
        for d in &mut self.td_sines {
            d.osc.set_half_step(half_h_s);
        }
        if let Some(b) = &mut self.base {
            b.osc.set_half_step(half_h_s);
        }
    }

    /// Puts every oscillator at `t`.
    pub(in crate::dynamics) fn seed(&mut self, t_s: f64) {
        for d in &mut self.td_sines {
            d.osc.seed(t_s);
        }
        if let Some(b) = &mut self.base {
            b.osc.seed(t_s);
        }
    }
}
