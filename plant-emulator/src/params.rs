//! Plant parameters: plain data, deserialised from the scenario document.
//!
//! Units are in the field names (`_rad`, `_deg`, `_nm`, `_ohm`, ...). Every field is documented
//! with the section of `spec/gimbal-model.md` it comes from.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// The saturation `Phi(u)` applied to the drive input (spec section 2, Eq. 3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema, Default)]
#[serde(rename_all = "snake_case")]
pub enum Saturation {
    /// `Phi(u) = phi_max * tanh(u / phi_max)` (the reference reading).
    #[default]
    Tanh,
    /// `Phi(u) = clamp(u, -phi_max, phi_max)` (allowed alternative, section 8).
    Clip,
}

/// The disturbance `delta(t)` of the reference plant, in rad/s^2 (spec section 2).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum ReferenceDisturbance {
    /// No disturbance: `delta = 0`.
    None,
    /// `delta(t) = sin(0.01 pi t) + cos(2 t) + sin(50 pi t) + delta_add(t)`, with
    /// `delta_add = 1 + r_k` for `t >= onset_s`, `r_k ~ U[0,1)` drawn once per period.
    Paper {
        /// Onset of `delta_add`, s (0.6 in the reference cases).
        #[serde(default = "default_onset_s")]
        onset_s: f64,
        /// Multiplies the whole `delta(t)` (1.0 in the reference cases).
        #[serde(default = "one")]
        scale: f64,
    },
}

fn default_onset_s() -> f64 {
    0.6
}
fn one() -> f64 {
    1.0
}

/// How the reference plant is integrated over a period.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema, Default)]
#[serde(rename_all = "snake_case")]
pub enum Integrator {
    /// RK4 sub-steps of `rk4_step_ns` (the reference of the equivalence tests, bit for bit).
    #[default]
    Rk4,
    /// The exact solution under the zero-order hold: the model is linear between samples
    /// once `Phi(u_k)` is held, and the disturbance's sinusoids and its step integrate in
    /// closed form. A hard stop is applied at the period's end (RK4: at each sub-step).
    Exact,
}

/// The reference ("paper-sim") plant of spec section 2:
/// `theta'' = -A theta' + B Phi(u) + delta(t)`, `A = A0 J0/J`, `B = B0 J0/J`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ReferencePlantParams {
    /// A0, 1/s (0.5).
    pub a0_per_s: f64,
    /// B0, rad/s^2 per unit of u (25).
    pub b0_rad_s2_per_u: f64,
    /// J0, kg m^2 (0.255 for the A-gimbal).
    pub j0_kg_m2: f64,
    /// phi_max, drive units (28).
    pub phi_max: f64,
    /// Shape of the saturation.
    #[serde(default)]
    pub saturation: Saturation,
    /// The disturbance delta(t).
    pub disturbance: ReferenceDisturbance,
    /// How it is integrated over a period (`rk4` by default; `hil sim --integrator`
    /// overrides it).
    #[serde(default)]
    pub integrator: Integrator,
}

/// How the drive input `u` reaches the motor (spec section 10.1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Drive {
    /// Voltage-driven armature: `L i' = V - R i - Ke theta'_rel`, `V = Phi(u)` volts.
    Voltage,
    /// Current loop: `i' = (i_ref - i) * 2 pi bandwidth_hz`, `i_ref = Gi Phi(u)`,
    /// `|i| <= current_limit_a`; the back-EMF is rejected by the loop.
    Current {
        /// Gi, A per unit of u.
        gain_a_per_u: f64,
        /// Closed current-loop bandwidth, Hz (1-2 kHz).
        bandwidth_hz: f64,
    },
}

/// DC torque motor (spec section 10.1, A-gimbal datasheet).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct MotorParams {
    /// Armature resistance, Ohm (5.45).
    pub resistance_ohm: f64,
    /// Armature inductance, H (3.57e-3).
    pub inductance_h: f64,
    /// Torque constant Kt, N m/A (1.7).
    pub kt_nm_per_a: f64,
    /// Back-EMF constant Ke, V s/rad (1.7).
    pub ke_v_s_per_rad: f64,
    /// Current limit, A (5, the peak rating).
    pub current_limit_a: f64,
    /// phi_max: the limit of Phi(u), in volts for a voltage drive, drive units for a current loop.
    pub phi_max: f64,
    /// Shape of the saturation.
    #[serde(default)]
    pub saturation: Saturation,
    /// How u reaches the armature.
    pub drive: Drive,
}

/// Coulomb + viscous + Stribeck friction with a Karnopp stick band (spec section 10.2).
///
/// slip (`|w| > w_z`): `Tf = [Tc + (Ts - Tc) exp(-(w/ws)^2)] sgn(w) + bv w`;
/// stick (`|w| <= w_z`): `Tf = clip(net, -Ts, Ts)`, holding `w = 0` while `|net| <= Ts`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct FrictionParams {
    /// Coulomb torque Tc, N m (0.3).
    pub coulomb_nm: f64,
    /// Static (breakaway) torque Ts, N m (0.45).
    pub static_nm: f64,
    /// Stribeck velocity ws, rad/s (0.005).
    pub stribeck_rad_s: f64,
    /// Viscous coefficient bv, N m s/rad (0.05).
    pub viscous_nm_s_per_rad: f64,
    /// Karnopp zero-velocity band w_z, rad/s (1e-4).
    pub stick_band_rad_s: f64,
}

/// Mass-imbalance torque Tg (spec section 10.3).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Imbalance {
    /// No imbalance torque.
    None,
    /// Tilted azimuth axis: `Tg = m g lc sin(gamma_base) sin(theta - theta_0)`.
    TiltedAzimuth {
        /// m*lc, kg m.
        m_lc_kg_m: f64,
        /// Tilt of the base, deg.
        gamma_base_deg: f64,
        /// Angle of the heavy side, deg.
        theta0_deg: f64,
    },
    /// Pitch-type axis: `Tg = m g lc cos(theta)`.
    Pitch {
        /// m*lc, kg m.
        m_lc_kg_m: f64,
    },
}

/// One component of the external disturbance torque Td, N m (spec section 10.1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum TorqueDisturbance {
    /// `Td = torque_nm` for `t >= start_s`.
    Step { start_s: f64, torque_nm: f64 },
    /// `Td = amplitude_nm sin(2 pi freq_hz t + phase_rad)`.
    Sine {
        amplitude_nm: f64,
        freq_hz: f64,
        #[serde(default)]
        phase_rad: f64,
    },
    /// `Td = torque_nm` on `[start_s, start_s + duration_s)`.
    Pulse {
        start_s: f64,
        duration_s: f64,
        torque_nm: f64,
    },
}

/// Base (carrier) motion about the axis (spec section 10.3).
///
/// The carrier turns about the gimbal axis at `w_b(t) = rate_amplitude_dps sin(2 pi freq_hz t)`
/// (converted to rad/s). Friction and back-EMF act on the relative rate `theta' - w_b`;
/// the gimbal state is inertial. A linear base acceleration
/// `a_b(t) = accel_amplitude_m_s2 sin(2 pi freq_hz t)` adds the torque `m lc a_b` on an axis
/// with an imbalance.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct BaseMotion {
    pub rate_amplitude_dps: f64,
    pub freq_hz: f64,
    #[serde(default)]
    pub accel_amplitude_m_s2: f64,
}

/// How the physical plant is integrated over a period.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema, Default)]
#[serde(rename_all = "snake_case")]
pub enum PhysicalIntegrator {
    /// RK4 sub-steps of `rk4_step_ns` over `(theta, omega, i)` (the reference of the
    /// equivalence tests, bit for bit).
    #[default]
    Rk4,
    /// Sub-steps of at most 100 us (`FAST_STEP_NS`), or of `rk4_step_ns` if coarser. A current
    /// loop's `i` is solved in closed form over each sub-step (`i_ref` is held over the
    /// period: `i(t0 + s) = i_ref + (i(t0) - i_ref) exp(-2 pi f_bw s)`), and `theta`, `omega`
    /// take RK4 with that current at the stage times, so the loop's stiffness no longer sets
    /// the step; a voltage drive takes RK4 over all three states, on sub-steps short enough
    /// that `h R / L <= 1/2` too (the A motor's `R/L` is 1527 1/s: 100 us gives 0.15). The
    /// stick and hard-stop checks run at each (coarser) sub-step's end. Its difference from
    /// `rk4` is bounded in the plant's tests (3e-4 rad, 5e-4 rad/s, 0.05 A over 4 s of an
    /// open-loop command) and stated in docs/performance.md; about 6x faster per period. A
    /// torque pulse is seen at the stage times only: one shorter than half a sub-step can
    /// fall between them.
    Fast,
}

/// The longest sub-step of [`PhysicalIntegrator::Fast`], ns (the spec's h = 100 us, which
/// it gives as converged for the reference plant, section 4).
pub const FAST_STEP_NS: u64 = 100_000;

/// The physical ("experiment-like") plant of spec section 10.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PhysicalPlantParams {
    /// Nominal inertia J0, kg m^2; the run's `dj` makes `J = J0 (1 + dj)`.
    pub j0_kg_m2: f64,
    pub motor: MotorParams,
    pub friction: FrictionParams,
    pub imbalance: Imbalance,
    /// External disturbance torque Td, the sum of these components.
    #[serde(default)]
    pub disturbances: Vec<TorqueDisturbance>,
    /// Carrier motion; none when absent.
    #[serde(default)]
    pub base_motion: Option<BaseMotion>,
    /// How it is integrated over a period (`rk4` by default; `hil sim --integrator fast`
    /// overrides it).
    #[serde(default)]
    pub integrator: PhysicalIntegrator,
}

/// Which model an axis uses.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum PlantModel {
    /// Spec section 2.
    Reference(ReferencePlantParams),
    /// Spec section 10.
    Physical(PhysicalPlantParams),
}

/// Incremental encoder: `theta_m = q round(theta/q)` (spec section 10.4).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct EncoderParams {
    /// Off: the controller sees the exact angle.
    pub enabled: bool,
    /// q, deg per count (6.866e-4 = 360/2^19).
    #[serde(default = "default_encoder_q")]
    pub resolution_deg: f64,
}

fn default_encoder_q() -> f64 {
    360.0 / f64::from(1u32 << 19)
}

/// Rate gyro: `w_m = qw round((w + b + n)/qw)`, white noise n, bias random walk b
/// (spec section 10.4).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct GyroParams {
    /// Off: the controller sees the exact rate.
    pub enabled: bool,
    /// qw, deg/s per LSB (2.384e-5 = 100/2^22).
    #[serde(default = "default_gyro_q")]
    pub resolution_dps: f64,
    /// Standard deviation of the white rate noise per sample, deg/s.
    #[serde(default)]
    pub noise_dps: f64,
    /// Bias random walk, deg/s per sqrt(s): `b_{k+1} = b_k + sigma sqrt(Ts) N(0,1)`.
    #[serde(default)]
    pub bias_walk_dps_per_sqrt_s: f64,
    /// Initial bias, deg/s.
    #[serde(default)]
    pub initial_bias_dps: f64,
}

fn default_gyro_q() -> f64 {
    100.0 / f64::from(1u32 << 22)
}

/// Sensors of one axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SensorParams {
    pub encoder: EncoderParams,
    pub gyro: GyroParams,
}

impl Default for SensorParams {
    fn default() -> Self {
        Self {
            encoder: EncoderParams {
                enabled: false,
                resolution_deg: default_encoder_q(),
            },
            gyro: GyroParams {
                enabled: false,
                resolution_dps: default_gyro_q(),
                noise_dps: 0.0,
                bias_walk_dps_per_sqrt_s: 0.0,
                initial_bias_dps: 0.0,
            },
        }
    }
}

/// One axis of the plant.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct AxisPlantParams {
    /// The dynamics.
    pub dynamics: PlantModel,
    /// Hard stops at `+/- travel_limit_deg`; none for a continuous axis (A).
    #[serde(default)]
    pub travel_limit_deg: Option<f64>,
    /// Initial angle, deg.
    #[serde(default)]
    pub initial_angle_deg: f64,
    /// Sensors; both off when absent.
    #[serde(default)]
    pub sensors: SensorParams,
}
