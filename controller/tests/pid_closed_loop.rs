//! Spec section 9, PID closed loop: the linear closed loop of the plant
//! `theta'' = -A0 theta' + B0 u` (no saturation, no disturbance) with the paper PID.
//!
//! The gains are not copied from the preset: they are identified by probing `Law::step`, so
//! the checks hold for the law as implemented (sign convention, units, forward-Euler integral).

use controller::{Law, LawInput, LawKind, LawParams, NominalModel, Preset, RefSample};
use nalgebra::{Complex, Matrix3};

const TS_S: f64 = 1e-3;

fn input(angle_rad: f64, rate_rad_s: f64) -> LawInput {
    LawInput {
        angle_rad,
        rate_rad_s,
        reference: RefSample::default(),
    }
}

/// (Kp, Ki, Kd) of the paper PID, identified from the law: `u = -(Kp e1 + Ki I + Kd e2)`.
fn probed_gains() -> (f64, f64, f64) {
    let params = LawParams::preset(LawKind::Pid, Preset::Paper);
    let mut law = Law::new(params, NominalModel::PAPER, TS_S);
    // e1 = 1 rad, I = 0: u = -Kp.
    let kp = -law.step(&input(1.0, 0.0)).u;
    // Now I = Ts * 1 rad; e1 = 0, e2 = 0: u = -Ki Ts.
    let ki = -law.step(&input(0.0, 0.0)).u / TS_S;
    law.reset();
    // e2 = 1 rad/s, I = 0: u = -Kd.
    let kd = -law.step(&input(0.0, 1.0)).u;
    (kp, ki, kd)
}

/// The closed-loop state matrix for the states `[I, theta, theta']` with `theta_d = 0`:
/// `I' = theta`, `theta'' = -A0 theta' - B0 (Kp theta + Ki I + Kd theta')`.
fn closed_loop_matrix() -> Matrix3<f64> {
    let (kp, ki, kd) = probed_gains();
    let NominalModel {
        a0_per_s: a0,
        b0_rad_s2_per_u: b0,
    } = NominalModel::PAPER;
    Matrix3::new(
        0.0,
        1.0,
        0.0, //
        0.0,
        0.0,
        1.0, //
        -b0 * ki,
        -b0 * kp,
        -a0 - b0 * kd,
    )
}

/// Coefficients `[c2, c1, c0]` of `det(sI - M) = s^3 + c2 s^2 + c1 s + c0`.
fn char_poly(m: &Matrix3<f64>) -> [f64; 3] {
    let minors = m[(0, 0)] * m[(1, 1)] - m[(0, 1)] * m[(1, 0)] + m[(0, 0)] * m[(2, 2)]
        - m[(0, 2)] * m[(2, 0)]
        + m[(1, 1)] * m[(2, 2)]
        - m[(1, 2)] * m[(2, 1)];
    [-m.trace(), minors, -m.determinant()]
}

#[test]
fn probed_gains_are_the_paper_pid() {
    let (kp, ki, kd) = probed_gains();
    assert!((kp - 1000.0).abs() < 1e-9, "Kp = {kp}");
    assert!((ki - 5.0).abs() < 1e-9, "Ki = {ki}");
    assert!((kd - 5.0).abs() < 1e-9, "Kd = {kd}");
}

#[test]
fn characteristic_polynomial() {
    let [c2, c1, c0] = char_poly(&closed_loop_matrix());
    assert!((c2 - 125.5).abs() < 1e-9, "c2 = {c2}");
    assert!((c1 - 25000.0).abs() < 1e-6, "c1 = {c1}");
    assert!((c0 - 125.0).abs() < 1e-6, "c0 = {c0}");
}

fn sorted_roots(c: [f64; 3]) -> Vec<Complex<f64>> {
    // Companion matrix of s^3 + c2 s^2 + c1 s + c0.
    let companion = Matrix3::new(
        -c[0], -c[1], -c[2], //
        1.0, 0.0, 0.0, //
        0.0, 1.0, 0.0,
    );
    let mut roots: Vec<Complex<f64>> = companion.complex_eigenvalues().iter().copied().collect();
    roots.sort_by(|a, b| a.re.total_cmp(&b.re).then(a.im.total_cmp(&b.im)));
    roots
}

#[test]
fn poles() {
    let m = closed_loop_matrix();
    let roots = sorted_roots(char_poly(&m));
    assert_eq!(roots.len(), 3);
    let (lo, hi, slow) = (roots[0], roots[1], roots[2]);
    assert!(
        (lo.re + 62.75).abs() < 5e-3 && (lo.im + 145.13).abs() < 5e-3,
        "{lo}"
    );
    assert!(
        (hi.re + 62.75).abs() < 5e-3 && (hi.im - 145.13).abs() < 5e-3,
        "{hi}"
    );
    assert!(
        (slow.re + 0.005).abs() < 1e-5 && slow.im.abs() < 1e-9,
        "{slow}"
    );
    // wn = 158.1 rad/s, zeta = 0.397.
    let wn = hi.norm();
    assert!((wn - 158.1).abs() < 0.05, "wn = {wn}");
    assert!((-hi.re / wn - 0.397).abs() < 5e-4, "zeta = {}", -hi.re / wn);
    // The state matrix has the same eigenvalues.
    let mut direct: Vec<Complex<f64>> = m.complex_eigenvalues().iter().copied().collect();
    direct.sort_by(|a, b| a.re.total_cmp(&b.re).then(a.im.total_cmp(&b.im)));
    for (a, b) in direct.iter().zip(&roots) {
        assert!((a - b).norm() < 1e-6 * (1.0 + b.norm()), "{a} vs {b}");
    }
}

/// Linear continuous closed loop for a unit step of theta_d at t = 0 (theta_d' = 0 for
/// t > 0: the derivative acts on the measured rate, no derivative kick), fine RK4.
#[test]
fn linear_step_overshoot() {
    let (kp, ki, kd) = probed_gains();
    let NominalModel {
        a0_per_s: a0,
        b0_rad_s2_per_u: b0,
    } = NominalModel::PAPER;
    let theta_d = 1.0;
    // x = [I, theta, theta'].
    let f = |x: [f64; 3]| {
        let e1 = x[1] - theta_d;
        let u = -(kp * e1 + ki * x[0] + kd * x[2]);
        [e1, x[2], -a0 * x[2] + b0 * u]
    };
    let axpy =
        |x: [f64; 3], a: f64, k: [f64; 3]| [x[0] + a * k[0], x[1] + a * k[1], x[2] + a * k[2]];
    let h = 1e-6;
    let mut x = [0.0; 3];
    let mut peak = 0.0_f64;
    for _ in 0..(0.3 / h) as usize {
        let k1 = f(x);
        let k2 = f(axpy(x, h / 2.0, k1));
        let k3 = f(axpy(x, h / 2.0, k2));
        let k4 = f(axpy(x, h, k3));
        for i in 0..3 {
            x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
        peak = peak.max(x[1]);
    }
    let overshoot_pct = (peak - theta_d) / theta_d * 100.0;
    assert!(
        (overshoot_pct - 25.7).abs() < 0.05,
        "overshoot {overshoot_pct} %"
    );
}

/// Phase of theta/theta_d at 4 pi rad/s. From `theta'' + A0 theta' = -B0 (Kp e1 + Ki I + Kd e2)`
/// with `e2 = theta' - theta_d'`, `I' = e1`:
///
/// ```text
/// theta/theta_d = B0 (Kd s^2 + Kp s + Ki) / (s^3 + (A0 + B0 Kd) s^2 + B0 Kp s + B0 Ki)
/// ```
#[test]
fn phase_at_4pi() {
    let (kp, ki, kd) = probed_gains();
    let b0 = NominalModel::PAPER.b0_rad_s2_per_u;
    let [c2, c1, c0] = char_poly(&closed_loop_matrix());
    let s = Complex::new(0.0, 4.0 * std::f64::consts::PI);
    let num = (s * s * kd + s * kp + ki) * b0;
    let den = s * s * s + s * s * c2 + s * c1 + c0;
    let phase_rad = (num / den).arg();
    assert!(
        (phase_rad + 6.5e-4).abs() < 0.05e-4,
        "phase {phase_rad} rad"
    );
}
