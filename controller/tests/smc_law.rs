//! Spec sections 5.2-5.5 and 9: the SMC control-law identity, sgn(0) = 0, and the
//! forward-Euler order of the controller states (section 4).
#![allow(clippy::disallowed_methods)] // expected values in std maths: tolerances, not seeded results

use controller::{
    Law, LawInput, LawKind, LawParams, NominalModel, Preset, RefSample, SmcParams, SwitchingGain,
    UncertaintyBound,
};
use proptest::prelude::*;

const TS_S: f64 = 1e-3;
const SMC_KINDS: [LawKind; 3] = [LawKind::Nftsmc, LawKind::Anftsmc, LawKind::Proposed];

fn smc(kind: LawKind, preset: Preset) -> SmcParams {
    match LawParams::preset(kind, preset) {
        LawParams::Smc(p) => p,
        LawParams::Pid(_) => panic!("{kind:?} is not an SMC"),
    }
}

fn sgn(x: f64) -> f64 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// kbar of Eq. 27, written out independently of the crate.
fn kbar(gain: &SwitchingGain, e1: f64, e2: f64) -> f64 {
    match *gain {
        SwitchingGain::Constant { k } => k,
        SwitchingGain::Variable {
            ka,
            lambda,
            sigma,
            sigma1,
            sigma2,
        } => {
            if e1.abs() >= sigma1 || e2.abs() >= sigma2 {
                lambda * ka
            } else {
                ka * (1.0 - (-e1 * e1 / sigma).exp())
            }
        }
    }
}

/// An error value: realistic, tiny, or exactly 0.
fn error_value(max: f64) -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => -max..max,
        2 => -1e-6..1e-6_f64,
        1 => -1e-12..1e-12_f64,
        1 => Just(0.0),
    ]
}

#[derive(Debug, Clone, Copy)]
struct State {
    theta_d: f64,
    theta_d_dot: f64,
    theta_d_ddot: f64,
    e1: f64,
    e2: f64,
    /// Steps taken at random states before the checked one (non-zero adaptive estimates).
    warmup: usize,
    warmup_scale: f64,
}

fn state() -> impl Strategy<Value = State> {
    (
        -0.3..0.3_f64,
        -3.0..3.0_f64,
        -30.0..30.0_f64,
        error_value(0.2),
        error_value(2.0),
        0usize..4,
        prop_oneof![Just(1.0), Just(1e3)],
    )
        .prop_map(
            |(theta_d, theta_d_dot, theta_d_ddot, e1, e2, warmup, warmup_scale)| State {
                theta_d,
                theta_d_dot,
                theta_d_ddot,
                e1,
                e2,
                warmup,
                warmup_scale,
            },
        )
}

/// The identity of spec section 9 for one parameter set and state: with no saturation and no
/// disturbance, `s'` from the plant equals `k2 beta |e2|^(beta-1) [-kbar s - (D + eta) sgn(s)]`.
fn check_identity(kind: LawKind, st: State) -> Result<(), TestCaseError> {
    let p = smc(kind, Preset::Paper);
    let nominal = NominalModel::PAPER;
    let (a0, b0) = (nominal.a0_per_s, nominal.b0_rad_s2_per_u);
    let mut law = Law::new(LawParams::Smc(p), nominal, TS_S);

    for i in 0..st.warmup {
        // Large errors so that |s| |e2|^(beta-1) and hence the estimates are not negligible.
        let x = st.warmup_scale * (0.1 + 0.05 * i as f64);
        law.step(&LawInput {
            angle_rad: x,
            rate_rad_s: -x,
            reference: RefSample::default(),
        });
    }

    let reference = RefSample {
        pos_rad: st.theta_d,
        vel_rad_s: st.theta_d_dot,
        acc_rad_s2: st.theta_d_ddot,
    };
    let theta = st.theta_d + st.e1;
    let theta_dot = st.theta_d_dot + st.e2;
    // The errors as the law sees them.
    let e1 = theta - st.theta_d;
    let e2 = theta_dot - st.theta_d_dot;
    let out = law.step(&LawInput {
        angle_rad: theta,
        rate_rad_s: theta_dot,
        reference,
    });
    let t = out.terms;
    prop_assert!(out.u.is_finite());
    prop_assert_eq!(out.u, t.u_eq + t.u_sw);
    prop_assert_eq!(t.e1_rad, e1);
    prop_assert_eq!(t.e2_rad_s, e2);

    // Independent evaluation of the surface, the gain and the bound.
    let (alpha, beta, k0, k1, k2) = (p.alpha, p.beta, p.k0, p.k1, p.k2);
    let s = k0 * e1 + k1 * e1.abs().powf(alpha) * sgn(e1) + k2 * e2.abs().powf(beta) * sgn(e2);
    let s_scale = k0 * e1.abs() + k1 * e1.abs().powf(alpha) + k2 * e2.abs().powf(beta);
    prop_assert!(
        (t.s - s).abs() <= 8.0 * f64::EPSILON * s_scale,
        "s {} vs {}",
        t.s,
        s
    );
    let kb = kbar(&p.gain, e1, e2);
    // `1 - exp(-x)` has an absolute rounding error of about eps (times ka).
    let kb_scale = match p.gain {
        SwitchingGain::Constant { k } => k,
        SwitchingGain::Variable { ka, lambda, .. } => ka * lambda.max(1.0),
    };
    prop_assert!(
        (t.kbar - kb).abs() <= 8.0 * f64::EPSILON * kb_scale,
        "kbar {} vs {}",
        t.kbar,
        kb
    );
    let d = match p.bound {
        UncertaintyBound::Fixed { d0, d1, d2 } => [d0, d1, d2],
        UncertaintyBound::Adaptive { .. } => t.d_hat,
    };
    let d_bound = d[0] + d[1] * e1.abs() + d[2] * e2 * e2;
    prop_assert!((t.d_bound - d_bound).abs() <= 8.0 * f64::EPSILON * d_bound.abs());
    let s_used = t.s;

    // Plant (no saturation, no disturbance) and the surface derivative.
    let e2_dot = -a0 * theta_dot + b0 * out.u - st.theta_d_ddot;
    let w = k2 * beta * e2.abs().powf(beta - 1.0);
    let surface_rate = (k0 + k1 * alpha * e1.abs().powf(alpha - 1.0)) * e2;
    let s_dot = surface_rate + w * e2_dot;
    let target = w * (-t.kbar * s_used - (t.d_bound + p.eta) * sgn(s_used));

    // Rounding scale: every magnitude that enters the cancellation.
    let scale = surface_rate.abs()
        + w * (a0 * theta_dot.abs()
            + b0 * (out.u.abs() + t.u_eq.abs() + t.u_sw.abs())
            + st.theta_d_ddot.abs()
            + (t.kbar * s_used).abs()
            + t.d_bound
            + p.eta);
    let tol = 32.0 * f64::EPSILON * scale;
    prop_assert!(
        (s_dot - target).abs() <= tol,
        "{:?}: s' = {:e}, target {:e}, diff {:e} > tol {:e}",
        kind,
        s_dot,
        target,
        (s_dot - target).abs(),
        tol
    );
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn control_law_identity_nftsmc(st in state()) {
        check_identity(LawKind::Nftsmc, st)?;
    }

    #[test]
    fn control_law_identity_anftsmc(st in state()) {
        check_identity(LawKind::Anftsmc, st)?;
    }

    #[test]
    fn control_law_identity_proposed(st in state()) {
        check_identity(LawKind::Proposed, st)?;
    }
}

/// sgn(0) = 0 and 0^p = 0: on e1 = e2 = 0 the switching part vanishes and
/// `u = theta_d''/B0 + A0 theta'/B0` exactly, with no NaN.
#[test]
fn sgn_zero_at_the_origin() {
    let nominal = NominalModel::PAPER;
    let (a0, b0) = (nominal.a0_per_s, nominal.b0_rad_s2_per_u);
    for preset in [Preset::Paper, Preset::Bench] {
        for kind in SMC_KINDS {
            let mut law = Law::new(LawParams::preset(kind, preset), nominal, TS_S);
            // Zero reference at rest: u = 0.
            let out = law.step(&LawInput::default());
            assert_eq!(out.u, 0.0, "{kind:?}");
            assert_eq!(out.terms.s, 0.0);
            assert_eq!(out.terms.u_sw, 0.0);
            // Non-zero estimates (adaptive laws), then a moving reference tracked exactly.
            for _ in 0..5 {
                law.step(&LawInput {
                    angle_rad: 0.5,
                    rate_rad_s: 3.0,
                    reference: RefSample::default(),
                });
            }
            let reference = RefSample {
                pos_rad: 0.01,
                vel_rad_s: 0.2,
                acc_rad_s2: -2.5,
            };
            let out = law.step(&LawInput {
                angle_rad: reference.pos_rad,
                rate_rad_s: reference.vel_rad_s,
                reference,
            });
            assert!(!out.u.is_nan());
            assert_eq!(out.terms.e1_rad, 0.0);
            assert_eq!(out.terms.e2_rad_s, 0.0);
            assert_eq!(out.terms.s, 0.0);
            assert_eq!(out.terms.u_sw, 0.0);
            assert_eq!(
                out.u,
                (reference.acc_rad_s2 + a0 * reference.vel_rad_s) / b0
            );
            assert_eq!(
                out.u,
                reference.acc_rad_s2 / b0 + a0 * reference.vel_rad_s / b0
            );
        }
    }
}

/// Forward Euler after u (section 4): u_0 uses I = 0 and d_h = 0; the next sample uses
/// `x_1 = x_0 + Ts x'_0`.
#[test]
fn states_advance_after_u() {
    let nominal = NominalModel::PAPER;
    let input = LawInput {
        angle_rad: 0.02,
        rate_rad_s: -0.3,
        reference: RefSample {
            pos_rad: 0.005,
            vel_rad_s: 0.1,
            acc_rad_s2: 1.0,
        },
    };
    let (e1, e2) = (0.02 - 0.005, -0.3 - 0.1);

    // PID.
    let mut law = Law::new(
        LawParams::preset(LawKind::Pid, Preset::Paper),
        nominal,
        TS_S,
    );
    let out0 = law.step(&input);
    assert_eq!(out0.terms.integral, 0.0);
    assert_eq!(out0.u, -(1000.0 * e1) + -(5.0 * 0.0 + 5.0 * e2));
    assert_eq!(law.integral(), TS_S * e1);
    let out1 = law.step(&input);
    assert_eq!(out1.terms.integral, TS_S * e1);
    assert_eq!(out1.u, -(1000.0 * e1) + -(5.0 * (TS_S * e1) + 5.0 * e2));
    law.reset();
    assert_eq!(law.integral(), 0.0);
    assert_eq!(law.step(&input), out0);

    // Adaptive SMCs.
    for kind in [LawKind::Anftsmc, LawKind::Proposed] {
        let p = smc(kind, Preset::Paper);
        let mut law = Law::new(LawParams::Smc(p), nominal, TS_S);
        let out0 = law.step(&input);
        assert_eq!(out0.terms.d_hat, [0.0; 3], "{kind:?}");
        assert_eq!(out0.terms.d_bound, 0.0);
        let s = out0.terms.s;
        assert!(s != 0.0);
        assert_eq!(
            out0.terms.u_sw,
            (-(0.0 + p.eta) * s.signum() - out0.terms.kbar * s) / nominal.b0_rad_s2_per_u
        );
        let g = s.abs() * e2.abs().powf(p.beta - 1.0) * TS_S;
        let expected = [0.1 * g, 0.1 * g * e1.abs(), 0.1 * g * e2 * e2];
        let d_hat = law.d_hat();
        for i in 0..3 {
            assert!(
                (d_hat[i] - expected[i]).abs() <= 4.0 * f64::EPSILON * expected[i],
                "{kind:?} d{i}h = {} vs {}",
                d_hat[i],
                expected[i]
            );
        }
        let out1 = law.step(&input);
        assert_eq!(out1.terms.d_hat, d_hat);
        let d_bound = d_hat[0] + d_hat[1] * e1.abs() + d_hat[2] * e2 * e2;
        assert!((out1.terms.d_bound - d_bound).abs() <= 4.0 * f64::EPSILON * d_bound);
        law.reset();
        assert_eq!(law.d_hat(), [0.0; 3]);
        assert_eq!(law.step(&input), out0);
    }

    // Fixed bound: no state, the d's are reported as d_hat.
    let mut law = Law::new(
        LawParams::preset(LawKind::Nftsmc, Preset::Paper),
        nominal,
        TS_S,
    );
    let a = law.step(&input);
    let b = law.step(&input);
    assert_eq!(a, b);
    assert_eq!(a.terms.d_hat, [10.0, 5.0, 2.0]);
}
