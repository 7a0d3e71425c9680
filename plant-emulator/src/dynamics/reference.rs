//! The reference plant of spec section 2: `theta'' = -A theta' + B Phi(u) + delta(t)`.

use crate::params::{Integrator, ReferenceDisturbance, ReferencePlantParams};
use crate::rng::{Purpose, Stream};
use crate::{status, Axis, PlantError};
use std::f64::consts::PI;

use super::*;

/// `theta'' = -A theta' + B Phi(u) + delta(t)`, `A = A0 J0/J`, `B = B0 J0/J`.
#[derive(Debug, Clone)]
pub(in crate::dynamics) struct ReferenceModel {
    /// A, 1/s.
    pub(in crate::dynamics) a_per_s: f64,
    /// B, rad/s^2 per unit u.
    pub(in crate::dynamics) b_rad_s2_per_u: f64,
    /// A and B as configured, before any [`AxisModifiers`].
    pub(in crate::dynamics) base_a_per_s: f64,
    pub(in crate::dynamics) base_b_rad_s2_per_u: f64,
    pub(in crate::dynamics) sat: Sat,
    pub(in crate::dynamics) disturbance: Option<PaperDisturbance>,
    /// The stream of the draws `r_k`.
    pub(in crate::dynamics) rng: Stream,
    /// Integrated in closed form (else RK4).
    pub(in crate::dynamics) exact: bool,
    /// What the closed form carries from one period to the next.
    pub(in crate::dynamics) carry: ExactCarry,
}

/// The three sinusoids of the paper disturbance, `(w rad/s, uses the cosine)`:
/// `sin(0.01 pi t)`, `cos(2 t)`, `sin(50 pi t)`.
const PAPER_SINUSOIDS: [(f64, bool); 3] = [(0.01 * PI, false), (2.0, true), (50.0 * PI, false)];

/// Periods between two exact `sin_cos` of the sinusoids in [`ExactCarry`]; between them the
/// rotation by one period carries them (an error of a few ulp per period).
const EXACT_RESEED_PERIODS: u32 = 1000;

/// `sin_cos(w t)` of each of [`PAPER_SINUSOIDS`] at one time.
type SinusoidsAt = [(f64, f64); 3];

/// The closed form's constants and the sinusoids at the end of the last period, so that a
/// period costs no `exp` and (but for one period in [`EXACT_RESEED_PERIODS`]) no `sin_cos`.
#[derive(Debug, Clone, Copy, Default)]
pub(in crate::dynamics) struct ExactCarry {
    /// `(A, T)` of `decay` (a fault's modifiers change A).
    key: (f64, f64),
    /// `(E, f1, f2)` of [`decay_integrals`] at `key`.
    decay: (f64, f64, f64),
    /// `t1` of the last period, s, and `sin_cos(w t1)` of each sinusoid there.
    t_s: Option<f64>,
    sin_cos: SinusoidsAt,
    /// `sin_cos(w T)`: the rotation by one period, for `rot_period_s`.
    rot: SinusoidsAt,
    rot_period_s: f64,
    /// Periods since the last exact `sin_cos`.
    since_seed: u32,
}

impl ExactCarry {
    /// `(E, f1, f2)` over `tau` at `a`, computed when either changed.
    fn decay(&mut self, a: f64, tau: f64) -> (f64, f64, f64) {
        if self.key != (a, tau) {
            self.key = (a, tau);
            self.decay = decay_integrals(a, tau);
        }
        self.decay
    }

    /// `sin_cos(w t)` of each sinusoid at `t0` and at `t1 = t0 + tau`: `t0`'s carried from
    /// the last period's end, `t1`'s by the rotation `sin(x + wT) = s cos wT + c sin wT`,
    /// `cos(x + wT) = c cos wT - s sin wT`, exact every [`EXACT_RESEED_PERIODS`].
    fn sinusoids(&mut self, t0: f64, t1: f64, tau: f64) -> (SinusoidsAt, SinusoidsAt) {
        let exact = |t: f64| PAPER_SINUSOIDS.map(|(w, _)| libm::sincos(w * t));
        let start = match self.t_s {
            Some(t) if t == t0 && self.since_seed < EXACT_RESEED_PERIODS => self.sin_cos,
            _ => {
                self.since_seed = 0;
                exact(t0)
            }
        };
        if self.rot_period_s != tau {
            self.rot_period_s = tau;
            self.rot = PAPER_SINUSOIDS.map(|(w, _)| libm::sincos(w * tau));
        }
        let mut end = start;
        for ((e, &(s, c)), &(rs, rc)) in end.iter_mut().zip(&start).zip(&self.rot) {
            *e = (s * rc + c * rs, c * rc - s * rs);
        }
        self.since_seed += 1;
        self.t_s = Some(t1);
        self.sin_cos = end;
        (start, end)
    }
}

impl ReferenceModel {
    pub(in crate::dynamics) fn new(
        axis: Axis,
        p: &ReferencePlantParams,
        dj: f64,
        seed: u64,
    ) -> Result<Self, PlantError> {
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
            exact: p.integrator == Integrator::Exact,
            carry: ExactCarry::default(),
        })
    }

    pub(in crate::dynamics) fn set_half_step(&mut self, half_h_s: f64) {
        if let Some(d) = &mut self.disturbance {
            for o in d.oscillators() {
                o.set_half_step(half_h_s);
            }
        }
    }

    /// One period: draws `r_k` (always, so the stream does not depend on the onset), then
    /// N RK4 sub-steps of `theta' = omega`, `omega' = -A omega + B Phi(u_k) + delta(t)`,
    /// each followed by the hard stop. Returns the status bits.
    pub(in crate::dynamics) fn step(
        &mut self,
        st: &mut State,
        n0: u64,
        u: f64,
        g: &Grid,
        limit_rad: Option<f64>,
    ) -> u32 {
        let r_k = self.rng.uniform01();
        let a = self.a_per_s;
        let b_phi = self.b_rad_s2_per_u * self.sat.apply(u);
        if self.exact {
            let (t0, t1) = (g.time_s(n0), g.time_s(n0 + 2 * u64::from(g.substeps)));
            let tau = g.h_s * f64::from(g.substeps);
            self.step_exact(st, (t0, t1, tau), b_phi, r_k, g.tol_s);
            let at_stop = hard_stop(st, limit_rad);
            return Self::status_bits(at_stop, u, self.sat.phi_max);
        }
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

        Self::status_bits(at_stop, u, self.sat.phi_max)
    }

    fn status_bits(at_stop: bool, u: f64, phi_max: f64) -> u32 {
        let mut bits = 0;
        if at_stop {
            bits |= status::AT_STOP;
        }
        if u.abs() >= phi_max {
            bits |= status::SATURATED;
        }
        bits
    }

    /// One period `[t0, t1]`, `T = t1 - t0`, in closed form: with `c = B Phi(u_k)` held,
    /// `omega' = -A omega + c + delta(t)` is linear, so
    ///
    /// `omega(t1) = E omega0 + int_t0^t1 e^{-A (t1 - s)} g(s) ds`, `E = e^{-A T}`,
    /// `theta(t1) = theta0 + int_t0^t1 omega dt`,
    ///
    /// for each term `g` of `c + delta`: the constant `c` (`f1 = (1 - E)/A`,
    /// `f2 = (T - f1)/A`), each sinusoid `e^{i w t}` through its particular solution
    /// `P(t) = e^{i w t} / (A + i w)` (`omega` gains `P(t1) - E P(t0)`, `theta`
    /// `int_t0^t1 P - P(t0) f1`), and `delta_add = 1 + r_k` from its onset on as a constant
    /// over the rest of the period.
    /// `tau` is the grid's period (the same every period; `t1 - t0` differs by rounding).
    fn step_exact(&mut self, st: &mut State, times: (f64, f64, f64), c: f64, r_k: f64, tol_s: f64) {
        let a = self.a_per_s;
        let (t0, t1, tau) = times;
        let (e, f1, f2) = self.carry.decay(a, tau);
        let (w0, th0) = (st.omega_rad_s, st.theta_rad);
        let mut w1 = e * w0 + c * f1;
        let mut th1 = th0 + w0 * f1 + c * f2;
        if let Some(d) = &self.disturbance {
            let k = d.scale;
            let (at0, at1) = self.carry.sinusoids(t0, t1, tau);
            for (i, &(w, cosine)) in PAPER_SINUSOIDS.iter().enumerate() {
                let (dw, dth) = sinusoid_response(a, w, cosine, at0[i], at1[i], e, f1);
                w1 += k * dw;
                th1 += k * dth;
            }
            // delta_add from its onset (the RK4's window, Side::Right, with its tolerance).
            let from = if d.onset_s <= t0 + tol_s {
                t0
            } else {
                d.onset_s
            };
            if from < t1 - tol_s {
                let (_, g1, g2) = decay_integrals(a, t1 - from);
                let add = k * (1.0 + r_k);
                w1 += add * g1;
                th1 += add * g2;
            }
        }
        st.omega_rad_s = w1;
        st.theta_rad = th1;
    }
}

/// `(E, f1, f2)` over `tau`: `E = e^{-a tau}`, `f1 = int_0^tau e^{-a s} ds = (1 - E)/a`,
/// `f2 = int_0^tau (1 - e^{-a s})/a ds = (tau - f1)/a`; their limits `tau`, `tau^2/2` as
/// `a -> 0`, and `f2` from its series where `a tau` is small (no cancellation).
fn decay_integrals(a: f64, tau: f64) -> (f64, f64, f64) {
    let x = a * tau;
    let e = libm::exp(-x);
    if x.abs() < 1e-2 {
        // f1 = tau (1 - x/2 + x^2/6 - x^3/24 + x^4/120), f2 = tau^2 (1/2 - x/6 + x^2/24 - x^3/120 + x^4/720).
        let f1 = tau * (1.0 - x / 2.0 + x * x / 6.0 - x * x * x / 24.0 + x * x * x * x / 120.0);
        let f2 =
            tau * tau * (0.5 - x / 6.0 + x * x / 24.0 - x * x * x / 120.0 + x * x * x * x / 720.0);
        return (e, f1, f2);
    }
    let f1 = -libm::expm1(-x) / a;
    (e, f1, (tau - f1) / a)
}

/// What `g(t) = sin(w t)` (or `cos(w t)`) contributes over `[t0, t1]` to `omega(t1)` and
/// `theta(t1)` of `omega' = -a omega + g`, from `omega = 0` at `t0` (`e`, `f1` of
/// [`decay_integrals`]): with `D = a^2 + w^2`, the particular solution and its integral are
///   sin: `P = (a sin - w cos)/D`, `Q = -(w sin + a cos)/(w D)`;
///   cos: `P = (a cos + w sin)/D`, `Q = -(w cos - a sin)/(w D)`;
/// and the contribution `(P(t1) - e P(t0), Q(t1) - Q(t0) - P(t0) f1)`; `at0`, `at1` are
/// `sin_cos(w t0)`, `sin_cos(w t1)`.
fn sinusoid_response(
    a: f64,
    w: f64,
    cosine: bool,
    at0: (f64, f64),
    at1: (f64, f64),
    e: f64,
    f1: f64,
) -> (f64, f64) {
    let d = a * a + w * w;
    let pq = |(s, c): (f64, f64)| {
        if cosine {
            ((a * c + w * s) / d, -(w * c - a * s) / (w * d))
        } else {
            ((a * s - w * c) / d, -(w * s + a * c) / (w * d))
        }
    };
    let (p0, q0) = pq(at0);
    let (p1, q1) = pq(at1);
    (p1 - e * p0, q1 - q0 - p0 * f1)
}
