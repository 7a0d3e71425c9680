//! One control law for one axis: a plain state struct stepped once per sample.

use crate::params::{
    check_positive, LawParams, NominalModel, ParamError, PidParams, SmcParams, SwitchingGain,
    UncertaintyBound,
};
use crate::reference::RefSample;
pub use axis::LawTerms;

/// What a law sees at sample k: the sensor outputs and the reference.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LawInput {
    /// Measured angle theta, rad.
    pub angle_rad: f64,
    /// Measured rate theta', rad/s.
    pub rate_rad_s: f64,
    /// Reference theta_d, theta_d', theta_d'' at `t_k`.
    pub reference: RefSample,
}

/// The result of one step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LawOutput {
    /// The command u_k, drive units (before the plant's saturation), `u_eq + u_sw`.
    pub u: f64,
    pub terms: LawTerms,
}

/// A control law with its state.
#[derive(Debug, Clone)]
pub struct Law {
    params: LawParams,
    nominal: NominalModel,
    period_s: f64,
    /// PID integral I, or the adaptive estimates [d0h, d1h, d2h].
    state: LawState,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum LawState {
    Pid { integral: f64 },
    Smc { d_hat: [f64; 3] },
}

/// `sgn(x)` with `sgn(0) = 0` (and `sgn(NaN) = NaN`), unlike `f64::signum`.
#[inline]
pub fn sgn(x: f64) -> f64 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else {
        x * 0.0
    }
}

/// `|x|^p` for `p >= 0`, with `0^p = 0` for `p > 0`; `powf` only when `p` is not 1 or 2.
#[inline]
fn abs_pow(x: f64, p: f64) -> f64 {
    let a = x.abs();
    if p == 1.0 {
        a
    } else if p == 2.0 {
        a * a
    } else {
        libm::pow(a, p)
    }
}

/// `(|x|^(beta-1), |x|^(2-beta))` for `1 < beta < 2`, both `0` at `x = 0`: the two powers of
/// `|e2|` the sliding-mode laws take (spec sections 5.2 and 5.3), with one `pow`:
///
/// ```text
/// |x|^(beta-1) = pow(|x|, beta-1),   |x|^(2-beta) = |x| / |x|^(beta-1)
/// ```
///
/// The quotient is within one rounding of `pow(|x|, 2-beta)`'s accuracy (`pow`'s error plus
/// the division's half ulp) wherever both powers are normal numbers; at `x = 0`, infinite,
/// NaN, or where either power is subnormal (the quotient would carry a subnormal's few
/// significant bits, or round on the subnormal grid) the second comes from `pow` too (`0/0`
/// would be NaN where `0^p = 0`). A `pow` is 40-63 ns of libm on this machine kind, a
/// division a few; one `pow` fewer measured 3-5 % of a one-axis lockstep period with the
/// proposed law (docs/performance.md).
#[inline]
fn e2_powers(x: f64, beta: f64) -> (f64, f64) {
    let a = x.abs();
    let bm1 = libm::pow(a, beta - 1.0);
    if bm1 >= f64::MIN_POSITIVE && a.is_finite() {
        let q = a / bm1;
        if q >= f64::MIN_POSITIVE {
            return (bm1, q);
        }
    }
    (bm1, libm::pow(a, 2.0 - beta))
}

/// `sig(x, p) = |x|^p sgn(x)` (spec notation), with `sig(0, p) = 0`.
#[inline]
pub fn sig(x: f64, p: f64) -> f64 {
    abs_pow(x, p) * sgn(x)
}

/// The switching gain kbar of the reaching law (spec section 5.4, Eq. 27):
///
/// ```text
/// kbar = k                              (constant gain)
/// kbar = lambda*ka                      if |e1| >= sigma1 or |e2| >= sigma2
///      = ka*(1 - exp(-e1^2/sigma))      otherwise
/// ```
///
/// `e1_rad` in rad, `e2_rad_s` in rad/s, sigma in rad^2. `1 - exp(-x)` is evaluated as
/// `-expm1(-x)` (same value, no cancellation near e1 = 0).
#[inline]
pub fn switching_gain(gain: &SwitchingGain, e1_rad: f64, e2_rad_s: f64) -> f64 {
    match *gain {
        SwitchingGain::Constant { k } => k,
        SwitchingGain::Variable {
            ka,
            lambda,
            sigma,
            sigma1,
            sigma2,
        } => {
            if e1_rad.abs() >= sigma1 || e2_rad_s.abs() >= sigma2 {
                lambda * ka
            } else {
                -ka * libm::expm1(-(e1_rad * e1_rad) / sigma)
            }
        }
    }
}

/// The sliding variable (spec section 5.2): `s = k0 e1 + k1 sig(e1, alpha) + k2 sig(e2, beta)`.
#[inline]
///
/// Evaluated as [`Law::step`] does: `sig(x, p) = |x| |x|^(p-1) sgn(x)`, so the value is the
/// same bit for bit as `LawTerms::s`.
pub fn sliding_variable(p: &SmcParams, e1_rad: f64, e2_rad_s: f64) -> f64 {
    let abs_e1 = e1_rad.abs();
    let abs_e2 = e2_rad_s.abs();
    p.k0 * e1_rad
        + p.k1 * (abs_e1 * abs_pow(e1_rad, p.alpha - 1.0) * sgn(e1_rad))
        + p.k2 * (abs_e2 * libm::pow(abs_e2, p.beta - 1.0) * sgn(e2_rad_s))
}

impl Law {
    /// A law with the parameters `params`, the nominal model `nominal` (A0, B0) and the
    /// sample period `period_s` (Ts, s; 1e-3 in the spec), in its initial state
    /// (`I(0) = 0`, `d_ih(0) = 0`).
    ///
    /// The parameters are not checked here: call [`Law::try_new`] (or
    /// [`LawParams::validate`] and [`NominalModel::validate`]) on untrusted input.
    pub fn new(params: LawParams, nominal: NominalModel, period_s: f64) -> Law {
        Law {
            params,
            nominal,
            period_s,
            state: LawState::initial(&params),
        }
    }

    /// [`Law::new`] after validating `params`, `nominal` and `period_s > 0` (field
    /// `"period_s"`).
    pub fn try_new(
        params: LawParams,
        nominal: NominalModel,
        period_s: f64,
    ) -> Result<Law, ParamError> {
        params.validate()?;
        nominal.validate()?;
        check_positive("period_s", period_s)?;
        Ok(Law::new(params, nominal, period_s))
    }

    /// The parameters.
    pub fn params(&self) -> &LawParams {
        &self.params
    }

    /// The nominal model (A0, B0).
    pub fn nominal(&self) -> &NominalModel {
        &self.nominal
    }

    /// The sample period Ts, s.
    pub fn period_s(&self) -> f64 {
        self.period_s
    }

    /// Back to the initial state: `I = 0`, `d_ih = 0`.
    pub fn reset(&mut self) {
        self.state = LawState::initial(&self.params);
    }

    /// The PID integral I, rad s (0 for the SMCs).
    pub fn integral(&self) -> f64 {
        match self.state {
            LawState::Pid { integral } => integral,
            LawState::Smc { .. } => 0.0,
        }
    }

    /// The adaptive estimates [d0h, d1h, d2h] that the next step will use (zeros for PID and
    /// the fixed-bound SMC).
    pub fn d_hat(&self) -> [f64; 3] {
        match self.state {
            LawState::Pid { .. } => [0.0; 3],
            LawState::Smc { d_hat } => d_hat,
        }
    }

    /// One sample k: computes `u_k` from the measurement and reference at `t_k` and the
    /// current state, then advances the state by forward Euler, `x_{k+1} = x_k + Ts x'_k`
    /// (spec section 4), with `x'_k` from the same sample. Allocation-free.
    ///
    /// With `e1 = theta - theta_d`, `e2 = theta' - theta_d'` (measured theta, theta'):
    ///
    /// * PID (section 5.1): `u = -(Kp e1 + Ki I + Kd e2)`, `I' = e1`.
    /// * SMC (sections 5.2-5.5):
    ///
    /// ```text
    /// s = k0 e1 + k1 sig(e1, alpha) + k2 sig(e2, beta)
    /// u = (1/B0) [ theta_d'' + A0 theta'
    ///              - (k0 + k1 alpha |e1|^(alpha-1)) |e2|^(2-beta) sgn(e2) / (k2 beta)
    ///              - (D + eta) sgn(s) - kbar s ]
    /// D = d0 + d1 |e1| + d2 e2^2        (fixed d's, or the estimates d_ih)
    /// d0h' = mu0 |s| |e2|^(beta-1),  d1h' = mu1 |s| |e2|^(beta-1) |e1|,
    /// d2h' = mu2 |s| |e2|^(beta-1) e2^2
    /// ```
    ///
    /// The returned `u` is exactly `terms.u_eq + terms.u_sw`.
    pub fn step(&mut self, input: &LawInput) -> LawOutput {
        let e1_rad = input.angle_rad - input.reference.pos_rad;
        let e2_rad_s = input.rate_rad_s - input.reference.vel_rad_s;
        match (&self.params, &mut self.state) {
            (LawParams::Pid(p), LawState::Pid { integral }) => {
                pid_step(p, self.period_s, integral, e1_rad, e2_rad_s)
            }
            (LawParams::Smc(p), LawState::Smc { d_hat }) => smc_step(
                p,
                &self.nominal,
                self.period_s,
                d_hat,
                input,
                e1_rad,
                e2_rad_s,
            ),
            // `state` is always built from `params` (`new`, `reset`): unreachable, but
            // recover rather than panic in a real-time loop.
            _ => {
                self.state = LawState::initial(&self.params);
                self.step(input)
            }
        }
    }
}

impl LawState {
    fn initial(params: &LawParams) -> LawState {
        match params {
            LawParams::Pid(_) => LawState::Pid { integral: 0.0 },
            LawParams::Smc(_) => LawState::Smc { d_hat: [0.0; 3] },
        }
    }
}

/// PID step (section 5.1): `u_k = -(Kp e1_k + Ki I_k + Kd e2_k)`, then `I_{k+1} = I_k + Ts e1_k`.
#[inline]
fn pid_step(
    p: &PidParams,
    period_s: f64,
    integral: &mut f64,
    e1_rad: f64,
    e2_rad_s: f64,
) -> LawOutput {
    let i_k = *integral;
    let u_eq = -(p.kp * e1_rad);
    let u_sw = -(p.ki * i_k + p.kd * e2_rad_s);
    let u = u_eq + u_sw;
    *integral = i_k + period_s * e1_rad;
    LawOutput {
        u,
        terms: LawTerms {
            e1_rad,
            e2_rad_s,
            u_eq,
            u_sw,
            integral: i_k,
            ..LawTerms::default()
        },
    }
}

/// SMC step (sections 5.2-5.5, see [`Law::step`]); the adaptive estimates are advanced by
/// forward Euler after `u_k` is computed from their current values.
#[inline]
fn smc_step(
    p: &SmcParams,
    nominal: &NominalModel,
    period_s: f64,
    d_hat: &mut [f64; 3],
    input: &LawInput,
    e1_rad: f64,
    e2_rad_s: f64,
) -> LawOutput {
    let abs_e1 = e1_rad.abs();
    let abs_e2 = e2_rad_s.abs();
    let sgn_e1 = sgn(e1_rad);
    let sgn_e2 = sgn(e2_rad_s);

    // |e1|^(alpha-1) (alpha >= 1), so sig(e1, alpha) = |e1| |e1|^(alpha-1) sgn(e1).
    let e1_pow_am1 = abs_pow(e1_rad, p.alpha - 1.0);
    // |e2|^(beta-1) and |e2|^(2-beta), both with 0^p = 0 since 1 < beta < 2.
    let (e2_pow_bm1, e2_pow_2mb) = e2_powers(abs_e2, p.beta);

    let s = p.k0 * e1_rad
        + p.k1 * (abs_e1 * e1_pow_am1 * sgn_e1)
        + p.k2 * (abs_e2 * e2_pow_bm1 * sgn_e2);

    let kbar = switching_gain(&p.gain, e1_rad, e2_rad_s);
    let d = match p.bound {
        UncertaintyBound::Fixed { d0, d1, d2 } => [d0, d1, d2],
        UncertaintyBound::Adaptive { .. } => *d_hat,
    };
    let d_bound = d[0] + d[1] * abs_e1 + d[2] * (e2_rad_s * e2_rad_s);

    let b0 = nominal.b0_rad_s2_per_u;
    let theta_rate = input.rate_rad_s;
    let r = &input.reference;
    let surface_term = (p.k0 + p.k1 * p.alpha * e1_pow_am1) * e2_pow_2mb * sgn_e2 / (p.k2 * p.beta);
    let u_eq = (r.acc_rad_s2 + nominal.a0_per_s * theta_rate - surface_term) / b0;
    let u_sw = (-(d_bound + p.eta) * sgn(s) - kbar * s) / b0;
    let u = u_eq + u_sw;

    if let UncertaintyBound::Adaptive { mu0, mu1, mu2 } = p.bound {
        let g = s.abs() * e2_pow_bm1 * period_s;
        d_hat[0] += mu0 * g;
        d_hat[1] += mu1 * g * abs_e1;
        d_hat[2] += mu2 * g * (e2_rad_s * e2_rad_s);
    }

    LawOutput {
        u,
        terms: LawTerms {
            e1_rad,
            e2_rad_s,
            s,
            kbar,
            d_bound,
            d_hat: d,
            u_eq,
            u_sw,
            integral: 0.0,
        },
    }
}

#[cfg(test)]
#[allow(clippy::disallowed_methods)] // expected values in std maths, with tolerances
mod tests {
    use super::*;

    #[test]
    fn sgn_and_sig_at_zero() {
        assert_eq!(sgn(0.0), 0.0);
        assert_eq!(sgn(-0.0), 0.0);
        assert_eq!(sgn(1e-300), 1.0);
        assert_eq!(sgn(-3.0), -1.0);
        assert!(sgn(f64::NAN).is_nan());
        assert_eq!(sig(0.0, 1.99), 0.0);
        assert_eq!(sig(-2.0, 2.0), -4.0);
        assert_eq!(sig(3.0, 1.0), 3.0);
        assert!((sig(-0.5, 1.5) + 0.5_f64.powf(1.5)).abs() < 1e-16);
    }

    /// The second power by division against `pow`: within 2 eps relative from the smallest
    /// subnormal to 1e300 rad/s for the betas of (1, 2) (the first is `pow` itself; a
    /// subnormal power is `pow`'s own); 0 at 0, inf at inf, NaN at NaN.
    #[test]
    fn e2_powers_agree_with_pow_within_two_eps() {
        let mut differs = false;
        for beta in [1.01, 1.2, 1.5, 1.8, 1.99] {
            let subnormals = (0..60).map(|i| f64::from_bits(1u64 << (i % 52)) * (1 + i) as f64);
            let normals = (0..=6000).map(|i| 10f64.powf(-300.0 + 0.1 * i as f64));
            for x in subnormals.chain([f64::MIN_POSITIVE]).chain(normals) {
                let (a, b) = e2_powers(-x, beta);
                assert_eq!(a, libm::pow(x, beta - 1.0));
                let want = libm::pow(x, 2.0 - beta);
                if want < f64::MIN_POSITIVE {
                    assert_eq!(b, want, "x {x:e} beta {beta}: a subnormal power is pow's");
                }
                let eps = ((b - want) / want).abs() / f64::EPSILON;
                assert!(eps <= 2.0, "x {x:e} beta {beta}: {eps} eps");
                differs |= b != want;
            }
            assert_eq!(e2_powers(0.0, beta), (0.0, 0.0));
            assert_eq!(e2_powers(-0.0, beta), (0.0, 0.0));
            assert_eq!(
                e2_powers(f64::INFINITY, beta),
                (f64::INFINITY, f64::INFINITY)
            );
            let (a, b) = e2_powers(f64::NAN, beta);
            assert!(a.is_nan() && b.is_nan());
        }
        assert!(
            differs,
            "the quotient differs from pow somewhere (else the test proves nothing)"
        );
    }

    #[test]
    fn switching_gain_eq27() {
        let g = SwitchingGain::Variable {
            ka: 20.0,
            lambda: 100.0,
            sigma: 0.1,
            sigma1: 0.01,
            sigma2: 0.01,
        };
        assert_eq!(switching_gain(&g, 0.01, 0.0), 2000.0);
        assert_eq!(switching_gain(&g, 0.0, -0.01), 2000.0);
        assert_eq!(switching_gain(&g, 0.0, 0.0), 0.0);
        // Spec 5.4: e1 = 1e-4 rad gives kbar = 2e-6.
        let k = switching_gain(&g, 1e-4, 0.0);
        assert!((k - 2e-6).abs() < 1e-12, "{k}");
        assert_eq!(
            switching_gain(&SwitchingGain::Constant { k: 200.0 }, 1.0, 1.0),
            200.0
        );
    }
}
