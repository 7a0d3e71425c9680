//! Spec section 9: kinematics on the ideal sliding surface s = 0,
//! `e1' = -((k0 |e1| + k1 e1^2)/k2)^(1/beta) sgn(e1)`, and a sampled SMC step response
//! that must sit close to it.
#![allow(clippy::disallowed_methods)] // expected values in std maths: tolerances, not seeded results

use controller::{
    Law, LawInput, LawKind, LawParams, NominalModel, Preset, Reference, SmcParams, StepPlateau,
};

const TS_S: f64 = 1e-3;
/// (step amplitude deg, 10-90 % rise time s, 90 -> 98 % time s), spec section 9.
const EXPECTED: [(f64, f64, f64); 3] = [
    (2.0, 0.1106, 0.0430),
    (5.0, 0.1306, 0.0611),
    (10.0, 0.1408, 0.0757),
];

fn paper_surface() -> SmcParams {
    match LawParams::preset(LawKind::Proposed, Preset::Paper) {
        LawParams::Smc(p) => p,
        LawParams::Pid(_) => unreachable!(),
    }
}

/// First time the samples `(t, y)` reach `level` (y increasing), linearly interpolated.
fn crossing(prev: (f64, f64), cur: (f64, f64), level: f64) -> f64 {
    prev.0 + (level - prev.1) / (cur.1 - prev.1) * (cur.0 - prev.0)
}

/// Times at which `theta = A + e1` first reaches 10 %, 90 % and 98 % of A on s = 0.
fn surface_times(p: &SmcParams, amplitude_rad: f64) -> [f64; 3] {
    let f = |e1: f64| {
        let v = ((p.k0 * e1.abs() + p.k1 * e1 * e1) / p.k2).powf(1.0 / p.beta);
        if e1 > 0.0 {
            -v
        } else if e1 < 0.0 {
            v
        } else {
            0.0
        }
    };
    let levels = [0.1, 0.9, 0.98];
    let mut times = [f64::NAN; 3];
    let h = 1e-6;
    let (mut t, mut e1) = (0.0, -amplitude_rad);
    let mut next = 0;
    while next < 3 && t < 1.0 {
        let k1 = f(e1);
        let k2 = f(e1 + h / 2.0 * k1);
        let k3 = f(e1 + h / 2.0 * k2);
        let k4 = f(e1 + h * k3);
        let e1_new = e1 + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
        let (y0, y1) = (1.0 + e1 / amplitude_rad, 1.0 + e1_new / amplitude_rad);
        while next < 3 && y1 >= levels[next] {
            times[next] = crossing((t, y0), (t + h, y1), levels[next]);
            next += 1;
        }
        t += h;
        e1 = e1_new;
    }
    times
}

#[test]
fn ideal_surface_rise_times() {
    let p = paper_surface();
    for (amplitude_deg, rise_s, tail_s) in EXPECTED {
        let [t10, t90, t98] = surface_times(&p, amplitude_deg.to_radians());
        let (rise, tail) = (t90 - t10, t98 - t90);
        eprintln!("{amplitude_deg} deg: rise {rise:.5} s, 90->98 {tail:.5} s");
        assert!(
            (rise - rise_s).abs() < 1e-3,
            "{amplitude_deg} deg: rise {rise} s vs {rise_s}"
        );
        assert!(
            (tail - tail_s).abs() < 1e-3,
            "{amplitude_deg} deg: 90->98 {tail} s vs {tail_s}"
        );
    }
}

/// The reference plant of section 2 without disturbance (`theta'' = -A0 theta' + B0 Phi(u)`,
/// `Phi = 28 tanh(u/28)`, nominal J), the law sampled at 1 ms with ZOH, RK4 at 10 us. A
/// single step from rest (each amplitude its own run, as on the bench): the sampled 10-90 %
/// rise time sits close to the surface kinematics.
#[test]
fn sampled_step_response_follows_the_surface() {
    let nominal = NominalModel::PAPER;
    let (a0, b0) = (nominal.a0_per_s, nominal.b0_rad_s2_per_u);
    let phi_max = 28.0;
    for kind in [LawKind::Nftsmc, LawKind::Anftsmc, LawKind::Proposed] {
        for (amplitude_deg, rise_s, _) in EXPECTED {
            let reference = Reference::Steps {
                plateaus: vec![StepPlateau {
                    start_s: 0.0,
                    end_s: 0.5,
                    amplitude_deg,
                }],
                base_deg: 0.0,
            };
            let mut law = Law::new(LawParams::preset(kind, Preset::Paper), nominal, TS_S);
            let (mut theta, mut omega) = (0.0_f64, 0.0_f64);
            let a = amplitude_deg.to_radians();
            let (mut t10, mut t90) = (None, None);
            let mut peak = 0.0_f64;
            for k in 0..500 {
                let t_s = k as f64 * TS_S;
                let y = theta / a;
                if t10.is_none() && y >= 0.1 {
                    t10 = Some(t_s);
                }
                if t90.is_none() && y >= 0.9 {
                    t90 = Some(t_s);
                }
                peak = peak.max(y);
                let out = law.step(&LawInput {
                    angle_rad: theta,
                    rate_rad_s: omega,
                    reference: reference.eval(t_s),
                });
                assert!(out.u.is_finite());
                let acc = |w: f64| -a0 * w + b0 * phi_max * (out.u / phi_max).tanh();
                let h = TS_S / 100.0;
                for _ in 0..100 {
                    let (p1, v1) = (omega, acc(omega));
                    let (p2, v2) = (omega + h / 2.0 * v1, acc(omega + h / 2.0 * v1));
                    let (p3, v3) = (omega + h / 2.0 * v2, acc(omega + h / 2.0 * v2));
                    let (p4, v4) = (omega + h * v3, acc(omega + h * v3));
                    theta += h / 6.0 * (p1 + 2.0 * p2 + 2.0 * p3 + p4);
                    omega += h / 6.0 * (v1 + 2.0 * v2 + 2.0 * v3 + v4);
                }
            }
            let rise = t90.expect("reaches 90 %") - t10.expect("reaches 10 %");
            eprintln!(
                "{kind:?} {amplitude_deg} deg: rise {rise:.4} s (surface {rise_s}), peak {peak:.4}"
            );
            assert!(
                (rise - rise_s).abs() < 6e-3,
                "{kind:?} {amplitude_deg} deg: rise {rise} s vs {rise_s}"
            );
            assert!(peak < 1.05, "{kind:?} {amplitude_deg} deg: peak {peak}");
        }
    }
}
