//! The three-axis gimbal plant emulator: pure physics, no I/O, no clock, no global RNG.
//!
//! One [`Plant`] holds up to three decoupled axes (A azimuth, R roll, P pitch). Each period
//! of the controller (1 ms) the caller
//! 1. reads the sensors at `t_k` with [`Plant::measure`] (the state before `u_k` is applied),
//! 2. hands the command `u_k` to [`Plant::step`], which holds it (ZOH) over `[t_k, t_k + Ts)`
//!    and integrates the dynamics with fixed-step RK4 at the inner step `h` (default 10 us).
//!
//! All randomness comes from ChaCha8 streams seeded by the run's seed, one stream per axis and
//! purpose, so the same seed and binary give identical samples on every machine.

pub mod params;

mod dynamics;
mod rng;
mod sensors;

pub use params::*;
pub use rng::standard_normal;

use thiserror::Error;

pub use axis::{status, Axis, AxisSample, AXIS_COUNT};

/// Configuration of a whole plant for one run.
#[derive(Debug, Clone, PartialEq)]
pub struct PlantConfig {
    /// Controller period Ts, ns (1_000_000).
    pub period_ns: u64,
    /// RK4 inner step h, ns (10_000); must divide `period_ns`.
    pub rk4_step_ns: u64,
    /// J deviation: `J = J0 (1 + dj)` on every axis (0, -0.15, +0.15 in the reference cases).
    pub dj: f64,
    /// The axes present; `None` is an axis that is not simulated.
    pub axes: [Option<AxisPlantParams>; AXIS_COUNT],
}

/// A configuration the plant cannot run.
#[derive(Debug, Error, PartialEq)]
pub enum PlantError {
    #[error("rk4_step_ns ({rk4_step_ns}) must be > 0 and divide period_ns ({period_ns})")]
    Step { period_ns: u64, rk4_step_ns: u64 },
    #[error("dj must be > -1 (J = J0 (1 + dj) > 0), got {0}")]
    InertiaDeviation(f64),
    #[error("axis {axis}: {field} must be {expected}, got {value}")]
    Param {
        axis: &'static str,
        /// The field's path in the axis's JSON form, e.g. `dynamics.physical.motor.resistance_ohm`.
        field: String,
        expected: &'static str,
        value: f64,
    },
}

/// The sensors of all axes at one sample time.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PlantSample {
    /// Sample index k.
    pub k: u64,
    /// `t_k = k Ts`, ns.
    pub t_ns: u64,
    /// Per axis; `None` for an axis that is not simulated.
    pub axes: [Option<AxisSample>; AXIS_COUNT],
}

/// Runtime changes of one axis's plant, for fault injection (a payload inertia step, a
/// friction increase). Scales of the configured values; the default (1, 1) is the plant as
/// configured, bit for bit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisModifiers {
    /// `J = J_cfg * inertia_scale` (> 0).
    pub inertia_scale: f64,
    /// Coulomb, static and viscous friction (reference model: the damping `A`) times this (>= 0).
    pub friction_scale: f64,
}

impl Default for AxisModifiers {
    fn default() -> Self {
        Self {
            inertia_scale: 1.0,
            friction_scale: 1.0,
        }
    }
}

/// The three-axis plant.
#[derive(Debug, Clone)]
pub struct Plant {
    period_ns: u64,
    substeps: u32,
    k: u64,
    axes: [Option<dynamics::AxisSim>; AXIS_COUNT],
}

impl Plant {
    /// Builds the plant at `t = 0` with the given seed.
    pub fn new(config: &PlantConfig, seed: u64) -> Result<Self, PlantError> {
        if config.rk4_step_ns == 0 || config.period_ns % config.rk4_step_ns != 0 {
            return Err(PlantError::Step {
                period_ns: config.period_ns,
                rk4_step_ns: config.rk4_step_ns,
            });
        }
        if !config.dj.is_finite() || config.dj <= -1.0 {
            return Err(PlantError::InertiaDeviation(config.dj));
        }
        let period_s = config.period_ns as f64 * 1e-9;
        let mut axes: [Option<dynamics::AxisSim>; AXIS_COUNT] = [None, None, None];
        for ax in Axis::ALL {
            if let Some(p) = &config.axes[ax.index()] {
                axes[ax.index()] = Some(dynamics::AxisSim::new(ax, p, config.dj, period_s, seed)?);
            }
        }
        Ok(Self {
            period_ns: config.period_ns,
            substeps: (config.period_ns / config.rk4_step_ns) as u32,
            k: 0,
            axes,
        })
    }

    /// Sample index k of the next [`Plant::measure`].
    pub fn k(&self) -> u64 {
        self.k
    }

    /// Controller period, ns.
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// Reads the sensors at `t_k` (the state before `u_k` is applied). Draws the sensor noise
    /// of period k: call it exactly once per period, before [`Plant::step`].
    pub fn measure(&mut self) -> PlantSample {
        let mut out = PlantSample {
            k: self.k,
            t_ns: self.k * self.period_ns,
            axes: [None; AXIS_COUNT],
        };
        for (slot, ax) in out.axes.iter_mut().zip(self.axes.iter_mut()) {
            *slot = ax.as_mut().map(|a| a.measure());
        }
        out
    }

    /// Changes an axis's plant from the next period on (see [`AxisModifiers`]); ignored for an
    /// absent axis and for non-finite or non-positive scales (which would break the physics).
    pub fn set_modifiers(&mut self, axis: Axis, m: AxisModifiers) {
        let valid = m.inertia_scale.is_finite()
            && m.inertia_scale > 0.0
            && m.friction_scale.is_finite()
            && m.friction_scale >= 0.0;
        if let (true, Some(a)) = (valid, self.axes[axis.index()].as_mut()) {
            a.set_modifiers(m);
        }
    }

    /// Holds `u_k` (drive units per axis; ignored for absent axes) over `[t_k, t_k + Ts)`,
    /// integrates with RK4 at the inner step and advances k.
    pub fn step(&mut self, u: [f64; AXIS_COUNT]) {
        dynamics::step_axes(&mut self.axes, self.k, u, self.substeps);
        self.k += 1;
    }
}
