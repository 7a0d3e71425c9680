//! Reference trajectories theta_d(t) with their first two derivatives (spec section 3).

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

pub use axis::RefSample;

/// One plateau of a step sequence: `theta_d = amplitude_deg` on `[start_s, end_s]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct StepPlateau {
    pub start_s: f64,
    pub end_s: f64,
    pub amplitude_deg: f64,
}

/// A reference trajectory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Reference {
    /// `theta_d = offset + a sin(2 pi f t + phase)` (Case 1: a = 1 deg, f = 2 Hz).
    Sine {
        amplitude_deg: f64,
        freq_hz: f64,
        #[serde(default)]
        phase_rad: f64,
        #[serde(default)]
        offset_deg: f64,
    },
    /// Plateaus (closed intervals), `base_deg` elsewhere; `theta_d' = theta_d'' = 0`
    /// (the impulses at the jumps are ignored, Eq. 43). Case 2: 2, 5, 10 deg on [0, 0.5],
    /// [1, 1.5], [2, 2.5].
    Steps {
        plateaus: Vec<StepPlateau>,
        #[serde(default)]
        base_deg: f64,
    },
    /// `theta_d = angle_deg` at all times.
    Hold { angle_deg: f64 },
}

use crate::params::{check_finite, check_positive, ParamError};

impl StepPlateau {
    /// Whether `t_s` lies in the closed interval `[start_s, end_s]`.
    #[inline]
    pub fn contains(&self, t_s: f64) -> bool {
        t_s >= self.start_s && t_s <= self.end_s
    }
}

impl Reference {
    /// Case 1 (spec section 3): `theta_d = 1 deg * sin(4 pi t)` (a = pi/180 rad, f = 2 Hz).
    pub fn paper_sine() -> Reference {
        Reference::Sine {
            amplitude_deg: 1.0,
            freq_hz: 2.0,
            phase_rad: 0.0,
            offset_deg: 0.0,
        }
    }

    /// Case 2 (spec section 3, Eq. 43): 2 deg on [0, 0.5] s, 5 deg on [1, 1.5] s, 10 deg on
    /// [2, 2.5] s, 0 elsewhere.
    pub fn paper_steps() -> Reference {
        let plateau = |start_s: f64, amplitude_deg: f64| StepPlateau {
            start_s,
            end_s: start_s + 0.5,
            amplitude_deg,
        };
        Reference::Steps {
            plateaus: vec![plateau(0.0, 2.0), plateau(1.0, 5.0), plateau(2.0, 10.0)],
            base_deg: 0.0,
        }
    }

    /// theta_d, theta_d', theta_d'' at `t_s` (spec section 3), in rad, rad/s, rad/s^2
    /// (the degree fields are converted with `pi/180`). Allocation-free.
    ///
    /// * Sine, `w = 2 pi f`: `theta_d = offset + a sin(w t + phase)`,
    ///   `theta_d' = a w cos(w t + phase)`, `theta_d'' = -a w^2 sin(w t + phase)`.
    /// * Steps: `amplitude_deg` of the first plateau whose closed interval `[start_s, end_s]`
    ///   contains t, `base_deg` elsewhere; `theta_d' = theta_d'' = 0` (the impulses at the
    ///   jumps are ignored, Eq. 43).
    /// * Hold: `angle_deg`, derivatives 0.
    pub fn eval(&self, t_s: f64) -> RefSample {
        match self {
            Reference::Sine {
                amplitude_deg,
                freq_hz,
                phase_rad,
                offset_deg,
            } => {
                let a_rad = amplitude_deg.to_radians();
                let w_rad_s = 2.0 * std::f64::consts::PI * freq_hz;
                let (sin, cos) = libm::sincos(w_rad_s * t_s + phase_rad);
                RefSample {
                    pos_rad: offset_deg.to_radians() + a_rad * sin,
                    vel_rad_s: a_rad * w_rad_s * cos,
                    acc_rad_s2: -a_rad * w_rad_s * w_rad_s * sin,
                }
            }
            Reference::Steps { plateaus, base_deg } => {
                let deg = plateaus
                    .iter()
                    .find(|p| p.contains(t_s))
                    .map_or(*base_deg, |p| p.amplitude_deg);
                RefSample {
                    pos_rad: deg.to_radians(),
                    vel_rad_s: 0.0,
                    acc_rad_s2: 0.0,
                }
            }
            Reference::Hold { angle_deg } => RefSample {
                pos_rad: angle_deg.to_radians(),
                vel_rad_s: 0.0,
                acc_rad_s2: 0.0,
            },
        }
    }

    /// Checks every number finite, `freq_hz > 0`, and for steps `end_s > start_s` with the
    /// plateaus in increasing time order and disjoint (`start_s` of each after the previous
    /// `end_s`, the intervals being closed). Fields are named by their JSON path, e.g.
    /// `"sine.freq_hz"` or `"steps.plateaus[1].start_s"`.
    pub fn validate(&self) -> Result<(), ParamError> {
        match self {
            Reference::Sine {
                amplitude_deg,
                freq_hz,
                phase_rad,
                offset_deg,
            } => {
                check_finite("sine.amplitude_deg", *amplitude_deg)?;
                check_positive("sine.freq_hz", *freq_hz)?;
                check_finite("sine.phase_rad", *phase_rad)?;
                check_finite("sine.offset_deg", *offset_deg)
            }
            Reference::Steps { plateaus, base_deg } => {
                check_finite("steps.base_deg", *base_deg)?;
                let mut previous_end_s = f64::NEG_INFINITY;
                for (i, p) in plateaus.iter().enumerate() {
                    check_finite(&format!("steps.plateaus[{i}].start_s"), p.start_s)?;
                    check_finite(&format!("steps.plateaus[{i}].end_s"), p.end_s)?;
                    check_finite(
                        &format!("steps.plateaus[{i}].amplitude_deg"),
                        p.amplitude_deg,
                    )?;
                    if p.end_s <= p.start_s {
                        return Err(ParamError::new(
                            format!("steps.plateaus[{i}].end_s"),
                            "end_s > start_s",
                            p.end_s,
                        ));
                    }
                    if p.start_s <= previous_end_s {
                        return Err(ParamError::new(
                            format!("steps.plateaus[{i}].start_s"),
                            "start_s > the previous plateau's end_s (ordered, non-overlapping)",
                            p.start_s,
                        ));
                    }
                    previous_end_s = p.end_s;
                }
                Ok(())
            }
            Reference::Hold { angle_deg } => check_finite("hold.angle_deg", *angle_deg),
        }
    }
}
