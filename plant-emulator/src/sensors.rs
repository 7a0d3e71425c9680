//! Encoder and rate gyro of one axis (spec section 10.4).
//!
//! * The encoder channel reports the angle `theta` of the plant state, which is inertial.
//!   With base motion the harness assumes the carrier attitude is compensated (the encoder
//!   angle plus the carrier attitude from the navigation system), i.e. the encoder channel
//!   reports the inertial angle.
//! * The gyro sits on the gimbal and measures the inertial rate `omega`.

use crate::rng::{Purpose, Stream};
use crate::{Axis, PlantError, SensorParams};

/// What the sensors report at one sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Reading {
    /// `theta_m`, rad.
    pub(crate) angle_rad: f64,
    /// `round(theta / q)` (0 when the encoder is off).
    pub(crate) encoder_counts: i64,
    /// `w_m`, rad/s.
    pub(crate) rate_rad_s: f64,
    /// `round((w + b + n) / qw)` (0 when the gyro is off).
    pub(crate) gyro_lsb: i64,
}

/// Encoder: `theta_m = q round(theta / q)`.
#[derive(Debug, Clone)]
struct Encoder {
    /// q, rad per count.
    q_rad: f64,
}

/// Gyro: `w_m = qw round((w + b + n) / qw)`, `n ~ N(0, sigma_n)`,
/// `b_{k+1} = b_k + sigma_b sqrt(Ts) N(0, 1)`.
#[derive(Debug, Clone)]
struct Gyro {
    /// qw, rad/s per LSB.
    qw_rad_s: f64,
    /// sigma_n, rad/s.
    noise_rad_s: f64,
    /// sigma_b sqrt(Ts), rad/s per sample.
    bias_step_rad_s: f64,
    /// b_k, rad/s.
    bias_rad_s: f64,
    noise: Stream,
    walk: Stream,
}

/// The sensors of one axis.
#[derive(Debug, Clone)]
pub(crate) struct Sensors {
    encoder: Option<Encoder>,
    gyro: Option<Gyro>,
}

fn param(field: &'static str, expected: &'static str, value: f64, axis: Axis) -> PlantError {
    PlantError::Param {
        axis: axis.name(),
        field: field.to_string(),
        expected,
        value,
    }
}

impl Sensors {
    /// Validates the parameters (only those of an enabled sensor) and builds the sensors.
    pub(crate) fn new(
        axis: Axis,
        p: &SensorParams,
        period_s: f64,
        seed: u64,
    ) -> Result<Self, PlantError> {
        let encoder = if p.encoder.enabled {
            let q = p.encoder.resolution_deg;
            if !(q > 0.0 && q.is_finite()) {
                return Err(param("sensors.encoder.resolution_deg", "> 0", q, axis));
            }
            Some(Encoder {
                q_rad: q.to_radians(),
            })
        } else {
            None
        };
        let gyro = if p.gyro.enabled {
            let g = &p.gyro;
            if !(g.resolution_dps > 0.0 && g.resolution_dps.is_finite()) {
                return Err(param(
                    "sensors.gyro.resolution_dps",
                    "> 0",
                    g.resolution_dps,
                    axis,
                ));
            }
            if !(g.noise_dps >= 0.0 && g.noise_dps.is_finite()) {
                return Err(param("sensors.gyro.noise_dps", ">= 0", g.noise_dps, axis));
            }
            if !(g.bias_walk_dps_per_sqrt_s >= 0.0 && g.bias_walk_dps_per_sqrt_s.is_finite()) {
                return Err(param(
                    "sensors.gyro.bias_walk_dps_per_sqrt_s",
                    ">= 0",
                    g.bias_walk_dps_per_sqrt_s,
                    axis,
                ));
            }
            if !g.initial_bias_dps.is_finite() {
                return Err(param(
                    "sensors.gyro.initial_bias_dps",
                    "finite",
                    g.initial_bias_dps,
                    axis,
                ));
            }
            Some(Gyro {
                qw_rad_s: g.resolution_dps.to_radians(),
                noise_rad_s: g.noise_dps.to_radians(),
                bias_step_rad_s: g.bias_walk_dps_per_sqrt_s.to_radians() * period_s.sqrt(),
                bias_rad_s: g.initial_bias_dps.to_radians(),
                noise: Stream::new(seed, axis, Purpose::GyroNoise),
                walk: Stream::new(seed, axis, Purpose::GyroBiasWalk),
            })
        } else {
            None
        };
        Ok(Self { encoder, gyro })
    }

    /// Reads the sensors for the true state `(theta, omega)` at `t_k`; call once per period.
    ///
    /// Encoder: `counts = round(theta / q)`, `theta_m = q counts`.
    /// Gyro: `lsb = round((omega + b_k + n_k) / qw)`, `w_m = qw lsb`, then
    /// `b_{k+1} = b_k + sigma_b sqrt(Ts) z_k`, with `n_k = sigma_n z'_k`, `z, z' ~ N(0, 1)`
    /// from two independent streams (drawn even when a sigma is 0, so the streams never shift).
    /// A disabled sensor reports the exact value and 0 counts.
    pub(crate) fn read(&mut self, theta_rad: f64, omega_rad_s: f64) -> Reading {
        let (angle_rad, encoder_counts) = match &self.encoder {
            Some(e) => {
                let n = (theta_rad / e.q_rad).round();
                (e.q_rad * n, n as i64)
            }
            None => (theta_rad, 0),
        };
        let (rate_rad_s, gyro_lsb) = match &mut self.gyro {
            Some(g) => {
                let n_rad_s = g.noise_rad_s * g.noise.standard_normal();
                let lsb = ((omega_rad_s + g.bias_rad_s + n_rad_s) / g.qw_rad_s).round();
                g.bias_rad_s += g.bias_step_rad_s * g.walk.standard_normal();
                (g.qw_rad_s * lsb, lsb as i64)
            }
            None => (omega_rad_s, 0),
        };
        Reading {
            angle_rad,
            encoder_counts,
            rate_rad_s,
            gyro_lsb,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params(enc: bool, gyro: bool, noise_dps: f64) -> SensorParams {
        let mut p = SensorParams::default();
        p.encoder.enabled = enc;
        p.gyro.enabled = gyro;
        p.gyro.noise_dps = noise_dps;
        p
    }

    #[test]
    fn disabled_sensors_are_exact() {
        let mut s = Sensors::new(Axis::A, &params(false, false, 0.0), 1e-3, 1).unwrap();
        let r = s.read(0.123_456_789, -1.5);
        assert_eq!(r.angle_rad, 0.123_456_789);
        assert_eq!(r.rate_rad_s, -1.5);
        assert_eq!(r.encoder_counts, 0);
        assert_eq!(r.gyro_lsb, 0);
    }

    #[test]
    fn quantisation_without_noise() {
        let mut s = Sensors::new(Axis::A, &params(true, true, 0.0), 1e-3, 1).unwrap();
        let q = (360.0 / f64::from(1u32 << 19)).to_radians();
        let qw = (100.0 / f64::from(1u32 << 22)).to_radians();
        let r = s.read(10.4 * q, -3.6 * qw);
        assert_eq!(r.encoder_counts, 10);
        assert_eq!(r.angle_rad, 10.0 * q);
        assert_eq!(r.gyro_lsb, -4);
        assert_eq!(r.rate_rad_s, -4.0 * qw);
    }

    #[test]
    fn bias_walk_has_the_right_spread() {
        // After N samples the bias has spread sigma_b sqrt(N Ts).
        let mut p = params(false, true, 0.0);
        p.gyro.bias_walk_dps_per_sqrt_s = 1.0;
        p.gyro.resolution_dps = 1e-9;
        let runs = 400;
        let n = 1000;
        let mut m2 = 0.0;
        for seed in 0..runs {
            let mut s = Sensors::new(Axis::R, &p, 1e-3, seed).unwrap();
            let mut last = 0.0;
            for _ in 0..=n {
                last = s.read(0.0, 0.0).rate_rad_s;
            }
            m2 += last * last;
        }
        let sd_dps = (m2 / f64::from(runs as u32)).sqrt().to_degrees();
        let expect = (f64::from(n) * 1e-3).sqrt();
        assert!((sd_dps / expect - 1.0).abs() < 0.12, "{sd_dps} vs {expect}");
    }

    #[test]
    fn bad_resolution_names_the_field() {
        let mut p = params(true, false, 0.0);
        p.encoder.resolution_deg = 0.0;
        match Sensors::new(Axis::P, &p, 1e-3, 0) {
            Err(PlantError::Param { axis, field, .. }) => {
                assert_eq!(axis, "P");
                assert_eq!(field, "sensors.encoder.resolution_deg");
            }
            other => panic!("{other:?}"),
        }
    }
}
