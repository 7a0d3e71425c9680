//! Behavioural tests of the plant through its public API (spec sections 2, 4, 9, 10).
#![allow(clippy::disallowed_methods)] // expected values in std maths: tolerances, not seeded results

use plant_emulator::*;
use std::f64::consts::PI;

const PERIOD_NS: u64 = 1_000_000;

fn reference_params(disturbance: ReferenceDisturbance) -> ReferencePlantParams {
    ReferencePlantParams {
        a0_per_s: 0.5,
        b0_rad_s2_per_u: 25.0,
        j0_kg_m2: 0.255,
        phi_max: 28.0,
        saturation: Saturation::Tanh,
        disturbance,
        integrator: Integrator::Rk4,
    }
}

fn paper() -> ReferenceDisturbance {
    ReferenceDisturbance::Paper {
        onset_s: 0.6,
        scale: 1.0,
    }
}

fn reference_axis(disturbance: ReferenceDisturbance) -> AxisPlantParams {
    AxisPlantParams {
        dynamics: PlantModel::Reference(reference_params(disturbance)),
        travel_limit_deg: None,
        initial_angle_deg: 0.0,
        sensors: SensorParams::default(),
    }
}

/// The A-gimbal of spec section 10 with the illustrative friction of section 10.2.
fn physical_params(drive: Drive) -> PhysicalPlantParams {
    PhysicalPlantParams {
        j0_kg_m2: 0.255,
        motor: MotorParams {
            resistance_ohm: 5.45,
            inductance_h: 3.57e-3,
            kt_nm_per_a: 1.7,
            ke_v_s_per_rad: 1.7,
            current_limit_a: 5.0,
            phi_max: 28.0,
            saturation: Saturation::Tanh,
            drive,
        },
        friction: FrictionParams {
            coulomb_nm: 0.3,
            static_nm: 0.45,
            stribeck_rad_s: 0.005,
            viscous_nm_s_per_rad: 0.05,
            stick_band_rad_s: 1e-4,
        },
        imbalance: Imbalance::None,
        disturbances: vec![],
        base_motion: None,
        integrator: PhysicalIntegrator::Rk4,
    }
}

fn physical_axis(p: PhysicalPlantParams) -> AxisPlantParams {
    AxisPlantParams {
        dynamics: PlantModel::Physical(p),
        travel_limit_deg: None,
        initial_angle_deg: 0.0,
        sensors: SensorParams::default(),
    }
}

fn config(rk4_step_ns: u64, dj: f64, axes: [Option<AxisPlantParams>; 3]) -> PlantConfig {
    PlantConfig {
        period_ns: PERIOD_NS,
        rk4_step_ns,
        dj,
        axes,
    }
}

/// Runs `n` periods with `u(k)` on every axis; returns the samples at t_0 .. t_n.
fn run(
    cfg: &PlantConfig,
    seed: u64,
    n: u64,
    mut u: impl FnMut(u64) -> [f64; 3],
) -> Vec<PlantSample> {
    let mut plant = Plant::new(cfg, seed).expect("valid config");
    let mut out = Vec::with_capacity(n as usize + 1);
    for k in 0..n {
        out.push(plant.measure());
        plant.step(u(k));
    }
    out.push(plant.measure());
    out
}

fn axis(s: &PlantSample, a: Axis) -> AxisSample {
    s.axes[a.index()].expect("axis present")
}

/// A fixed command sequence that crosses into the tanh region.
fn test_command(k: u64) -> [f64; 3] {
    let t = k as f64 * 1e-3;
    let u = 30.0 * (2.0 * PI * 5.0 * t).sin() + 3.0 * (2.0 * PI * 37.0 * t).cos();
    [u, -0.5 * u, 0.2 * u + 1.0]
}

// (a) RK4 convergence (spec sections 4 and 9).
#[test]
fn rk4_inner_step_is_converged_to_six_digits() {
    let axes = [
        Some(reference_axis(paper())),
        Some(reference_axis(paper())),
        Some(reference_axis(ReferenceDisturbance::None)),
    ];
    let fine = run(&config(2_500, 0.0, axes.clone()), 5, 1000, test_command);
    for step_ns in [10_000, 100_000] {
        let coarse = run(&config(step_ns, 0.0, axes.clone()), 5, 1000, test_command);
        for a in Axis::ALL {
            let scale_theta = fine
                .iter()
                .map(|s| axis(s, a).angle_rad.abs())
                .fold(0.0, f64::max);
            let scale_rate = fine
                .iter()
                .map(|s| axis(s, a).rate_rad_s.abs())
                .fold(0.0, f64::max);
            let mut worst_theta: f64 = 0.0;
            let mut worst_rate: f64 = 0.0;
            for (f, c) in fine.iter().zip(&coarse) {
                let (f, c) = (axis(f, a), axis(c, a));
                worst_theta = worst_theta.max((f.angle_rad - c.angle_rad).abs() / scale_theta);
                worst_rate = worst_rate.max((f.rate_rad_s - c.rate_rad_s).abs() / scale_rate);
                // 6 significant digits sample by sample (relative, with a floor at 1e-6 of the
                // run's scale for the zero crossings).
                assert!(
                    (f.angle_rad - c.angle_rad).abs()
                        <= 5e-7 * f.angle_rad.abs().max(1e-6 * scale_theta),
                    "h = {step_ns} ns, axis {a:?}: theta {} vs {}",
                    f.angle_rad,
                    c.angle_rad
                );
            }
            eprintln!(
                "h = {step_ns} ns, axis {a:?}: worst theta {worst_theta:e}, rate {worst_rate:e}"
            );
            assert!(worst_theta < 5e-7, "h = {step_ns}: theta {worst_theta:e}");
            assert!(worst_rate < 5e-7, "h = {step_ns}: rate {worst_rate:e}");
        }
    }
}

/// `theta(t)` of `theta'' = -A theta' + B c` from rest:
/// `theta = (B c / A) (t + expm1(-A t) / A)`.
fn closed_form(a: f64, bc: f64, t: f64) -> (f64, f64) {
    let x = a * t;
    let theta = bc / (a * a) * (x + (-x).exp_m1());
    let omega = -bc / a * (-x).exp_m1();
    (theta, omega)
}

// (b) and (g): analytic solution, with the J deviation scaling A and B by J0/J.
#[test]
fn reference_plant_matches_the_closed_form() {
    for dj in [0.0, -0.15, 0.15] {
        let u = 0.5;
        let cfg = config(
            10_000,
            dj,
            [Some(reference_axis(ReferenceDisturbance::None)), None, None],
        );
        let samples = run(&cfg, 1, 1000, |_| [u, 0.0, 0.0]);
        let ratio = 0.255 / (0.255 * (1.0 + dj));
        let (a, b) = (0.5 * ratio, 25.0 * ratio);
        let bc = b * 28.0 * (u / 28.0_f64).tanh();
        for s in &samples[10..] {
            let t = s.t_ns as f64 * 1e-9;
            let (theta, omega) = closed_form(a, bc, t);
            let x = axis(s, Axis::A);
            assert!(
                ((x.angle_rad - theta) / theta).abs() < 1e-9,
                "dj {dj} t {t}: {} vs {theta}",
                x.angle_rad
            );
            assert!(((x.rate_rad_s - omega) / omega).abs() < 1e-9);
            assert_eq!(x.status, 0);
        }
    }
}

// (c) determinism.
#[test]
fn same_seed_gives_identical_samples_and_seeds_differ() {
    let mut sensors = SensorParams::default();
    sensors.encoder.enabled = true;
    sensors.gyro.enabled = true;
    sensors.gyro.noise_dps = 0.01;
    sensors.gyro.bias_walk_dps_per_sqrt_s = 0.001;
    let mut ref_axis = reference_axis(paper());
    ref_axis.sensors = sensors;
    let mut phys = physical_params(Drive::Voltage);
    phys.base_motion = Some(BaseMotion {
        rate_amplitude_dps: 2.0,
        freq_hz: 1.5,
        accel_amplitude_m_s2: 0.5,
    });
    phys.imbalance = Imbalance::Pitch { m_lc_kg_m: 0.02 };
    let mut phys_axis = physical_axis(phys);
    phys_axis.sensors = sensors;
    let cfg = config(
        10_000,
        0.0,
        [Some(ref_axis.clone()), Some(phys_axis), Some(ref_axis)],
    );
    let cmd = |k: u64| {
        let t = k as f64 * 1e-3;
        [2.0 * (3.0 * t).sin(), 3.0 * (5.0 * t).sin(), 0.1]
    };
    let a = run(&cfg, 1234, 1000, cmd);
    let b = run(&cfg, 1234, 1000, cmd);
    assert_eq!(a, b);
    let c = run(&cfg, 1235, 1000, cmd);
    assert_ne!(a, c);
    // The gyro readings differ from the first sample on; the disturbance draws only act after
    // the 0.6 s onset, so the true angles agree before it and differ after it.
    assert_ne!(axis(&a[1], Axis::A).gyro_lsb, axis(&c[1], Axis::A).gyro_lsb);
    assert_eq!(
        axis(&a[600], Axis::A).angle_rad,
        axis(&c[600], Axis::A).angle_rad
    );
    assert_ne!(
        axis(&a[1000], Axis::A).angle_rad,
        axis(&c[1000], Axis::A).angle_rad
    );
    // Axes A and P have the same parameters but their own streams.
    assert_ne!(
        axis(&a[1000], Axis::A).angle_rad,
        axis(&a[1000], Axis::P).angle_rad
    );
}

// (d) hard stop.
#[test]
fn pitch_axis_ends_exactly_at_the_stop() {
    let limit = 45.0_f64.to_radians();
    let mut reference = reference_axis(ReferenceDisturbance::None);
    reference.travel_limit_deg = Some(45.0);
    let mut phys = physical_params(Drive::Voltage);
    phys.j0_kg_m2 = 0.05;
    phys.imbalance = Imbalance::Pitch { m_lc_kg_m: 0.02 };
    let mut physical = physical_axis(phys);
    physical.travel_limit_deg = Some(45.0);
    for (params, u) in [(reference, 100.0), (physical, 28.0)] {
        for sign in [1.0, -1.0] {
            let cfg = config(10_000, 0.0, [None, None, Some(params.clone())]);
            let samples = run(&cfg, 3, 1000, |_| [0.0, 0.0, sign * u]);
            for s in &samples {
                assert!(axis(s, Axis::P).angle_rad.abs() <= limit);
            }
            let last = axis(samples.last().unwrap(), Axis::P);
            assert_eq!(last.angle_rad, sign * limit);
            assert_eq!(last.rate_rad_s, 0.0);
            assert_ne!(last.status & status::AT_STOP, 0);
            assert_ne!(last.status & status::SATURATED, 0);
            // It leaves the stop when the command reverses.
            let mut plant = Plant::new(&cfg, 3).unwrap();
            for _ in 0..1000 {
                plant.measure();
                plant.step([0.0, 0.0, sign * u]);
            }
            for _ in 0..50 {
                plant.measure();
                plant.step([0.0, 0.0, -sign * u]);
            }
            let back = plant.measure().axes[Axis::P.index()].unwrap();
            assert!(back.angle_rad.abs() < limit);
            assert_eq!(back.status & status::AT_STOP, 0);
        }
    }
}

#[test]
fn continuous_axis_never_wraps() {
    let cfg = config(
        10_000,
        0.0,
        [Some(reference_axis(ReferenceDisturbance::None)), None, None],
    );
    let samples = run(&cfg, 0, 2000, |_| [5.0, 0.0, 0.0]);
    let last = axis(samples.last().unwrap(), Axis::A);
    assert!(last.angle_rad > 4.0 * PI, "{}", last.angle_rad);
    assert_eq!(last.status & status::AT_STOP, 0);
}

// (e) stick-slip under a slow voltage ramp.
#[test]
fn slow_voltage_ramp_sticks_then_breaks_away() {
    let cfg = config(
        10_000,
        0.0,
        [
            Some(physical_axis(physical_params(Drive::Voltage))),
            None,
            None,
        ],
    );
    // 1 V/s: Kt i reaches Ts = 0.45 N m at V = 0.45 * 5.45 / 1.7 = 1.44 V.
    let samples = run(&cfg, 0, 2000, |k| [k as f64 * 1e-3, 0.0, 0.0]);
    let ts_nm = 0.45;
    let torque = |x: &AxisSample| 1.7 * x.current_a;
    let first_move = samples
        .iter()
        .position(|s| axis(s, Axis::A).rate_rad_s != 0.0)
        .expect("breaks away");
    for s in &samples[..first_move] {
        let x = axis(s, Axis::A);
        assert_eq!(x.rate_rad_s, 0.0);
        assert_ne!(x.status & status::STUCK, 0, "t = {} ns", s.t_ns);
    }
    for s in &samples {
        let x = axis(s, Axis::A);
        if torque(&x) < ts_nm && s.t_ns < samples[first_move].t_ns {
            assert_eq!(x.rate_rad_s, 0.0);
        }
    }
    // The break happens within one period of Kt i crossing Ts, and not before.
    let before = axis(&samples[first_move - 1], Axis::A);
    let at = axis(&samples[first_move], Axis::A);
    assert!(torque(&before) <= ts_nm + 1e-12, "{}", torque(&before));
    assert!(torque(&at) > ts_nm - 1e-3, "{}", torque(&at));
    let t_break = samples[first_move].t_ns as f64 * 1e-9;
    assert!((1.43..1.46).contains(&t_break), "t_break {t_break}");
    assert_eq!(at.status & status::STUCK, 0);
    // And then it slides, faster and faster.
    let later = axis(&samples[first_move + 200], Axis::A);
    assert!(later.rate_rad_s > 0.01, "{}", later.rate_rad_s);
    assert_eq!(later.status & status::STUCK, 0);
}

#[test]
fn low_speed_sine_shows_repeated_stick_slip() {
    let cfg = config(
        10_000,
        0.0,
        [
            Some(physical_axis(physical_params(Drive::Voltage))),
            None,
            None,
        ],
    );
    let samples = run(&cfg, 0, 4000, |k| {
        [2.0 * (PI * k as f64 * 1e-3).sin(), 0.0, 0.0]
    });
    let stuck: Vec<bool> = samples
        .iter()
        .map(|s| axis(s, Axis::A).status & status::STUCK != 0)
        .collect();
    let breakaways = stuck.windows(2).filter(|w| w[0] && !w[1]).count();
    let sticks = stuck.windows(2).filter(|w| !w[0] && w[1]).count();
    assert!(breakaways >= 3, "{breakaways}");
    assert!(sticks >= 3, "{sticks}");
    for (s, &st) in samples.iter().zip(&stuck) {
        if st {
            assert_eq!(axis(s, Axis::A).rate_rad_s, 0.0);
        }
    }
}

#[test]
fn resistive_armature_matches_the_inductive_one() {
    let mut r = physical_params(Drive::Voltage);
    r.motor.inductance_h = 0.0;
    let cfg_l = config(
        10_000,
        0.0,
        [
            Some(physical_axis(physical_params(Drive::Voltage))),
            None,
            None,
        ],
    );
    let cfg_r = config(10_000, 0.0, [Some(physical_axis(r)), None, None]);
    let cmd = |_| [6.0, 0.0, 0.0];
    let a = run(&cfg_l, 0, 1000, cmd);
    let b = run(&cfg_r, 0, 1000, cmd);
    let (a, b) = (
        axis(a.last().unwrap(), Axis::A),
        axis(b.last().unwrap(), Axis::A),
    );
    // tau_e = 0.655 ms against tau_m = 0.475 s.
    assert!(
        (a.rate_rad_s / b.rate_rad_s - 1.0).abs() < 5e-3,
        "{a:?} {b:?}"
    );
    assert!(
        (a.current_a / b.current_a - 1.0).abs() < 5e-3,
        "{a:?} {b:?}"
    );
}

#[test]
fn current_loop_reaches_its_reference_and_limit() {
    let drive = Drive::Current {
        gain_a_per_u: 0.1,
        bandwidth_hz: 1500.0,
    };
    let mut p = physical_params(drive);
    p.friction.static_nm = 0.0;
    p.friction.coulomb_nm = 0.0;
    p.friction.viscous_nm_s_per_rad = 0.0;
    let cfg = config(10_000, 0.0, [Some(physical_axis(p)), None, None]);
    let u = 10.0;
    let samples = run(&cfg, 0, 100, |_| [u, 0.0, 0.0]);
    let i_ref = 0.1 * 28.0 * (u / 28.0_f64).tanh();
    let last = axis(samples.last().unwrap(), Axis::A);
    assert!((last.current_a - i_ref).abs() < 1e-9, "{}", last.current_a);
    // Free inertia: omega(t) ~ Kt i_ref t / J (minus the loop lag 1/(2 pi 1500)).
    let t = 0.1;
    let want = 1.7 * i_ref / 0.255 * (t - 1.0 / (2.0 * PI * 1500.0));
    assert!(
        (last.rate_rad_s / want - 1.0).abs() < 1e-6,
        "{} vs {want}",
        last.rate_rad_s
    );
    assert_eq!(last.status & status::SATURATED, 0);
    // Gi Phi(u) beyond 5 A: the reference is clamped, SATURATED.
    let mut p = physical_params(Drive::Current {
        gain_a_per_u: 1.0,
        bandwidth_hz: 1500.0,
    });
    p.friction.static_nm = 0.3;
    let cfg = config(10_000, 0.0, [Some(physical_axis(p)), None, None]);
    let samples = run(&cfg, 0, 50, |_| [20.0, 0.0, 0.0]);
    let last = axis(samples.last().unwrap(), Axis::A);
    assert!((last.current_a - 5.0).abs() < 1e-9);
    assert_ne!(last.status & status::SATURATED, 0);
}

#[test]
fn base_motion_is_isolated_without_friction_and_followed_when_stuck() {
    let base = BaseMotion {
        rate_amplitude_dps: 10.0,
        freq_hz: 2.0,
        accel_amplitude_m_s2: 0.0,
    };
    // Frictionless, no back-EMF: the gimbal stays inertially still.
    let mut free = physical_params(Drive::Voltage);
    free.motor.ke_v_s_per_rad = 0.0;
    free.friction = FrictionParams {
        coulomb_nm: 0.0,
        static_nm: 0.0,
        stribeck_rad_s: 0.005,
        viscous_nm_s_per_rad: 0.0,
        stick_band_rad_s: 0.0,
    };
    free.base_motion = Some(base);
    let samples = run(
        &config(10_000, 0.0, [Some(physical_axis(free)), None, None]),
        0,
        1000,
        |_| [0.0; 3],
    );
    for s in &samples {
        assert!(axis(s, Axis::A).rate_rad_s.abs() < 1e-12);
    }
    // A static friction far above the inertial torque J w_b': the gimbal is dragged along.
    let mut held = physical_params(Drive::Voltage);
    held.friction.static_nm = 10.0;
    held.base_motion = Some(base);
    let samples = run(
        &config(10_000, 0.0, [Some(physical_axis(held)), None, None]),
        0,
        1000,
        |_| [0.0; 3],
    );
    for s in &samples[1..] {
        let t = s.t_ns as f64 * 1e-9;
        let w_b = 10.0_f64.to_radians() * (2.0 * PI * 2.0 * t).sin();
        let x = axis(s, Axis::A);
        assert!((x.rate_rad_s - w_b).abs() < 1e-12, "t {t}");
        assert_ne!(x.status & status::STUCK, 0);
    }
}

#[test]
fn torque_disturbances_act_on_the_axis() {
    let mut p = physical_params(Drive::Voltage);
    p.friction.static_nm = 0.0;
    p.friction.coulomb_nm = 0.0;
    p.friction.viscous_nm_s_per_rad = 0.0;
    p.motor.ke_v_s_per_rad = 0.0;
    p.disturbances = vec![
        TorqueDisturbance::Step {
            start_s: 0.1,
            torque_nm: 0.5,
        },
        TorqueDisturbance::Pulse {
            start_s: 0.2,
            duration_s: 0.1,
            torque_nm: -1.0,
        },
        TorqueDisturbance::Sine {
            amplitude_nm: 0.2,
            freq_hz: 5.0,
            phase_rad: 0.0,
        },
    ];
    let samples = run(
        &config(10_000, 0.0, [Some(physical_axis(p)), None, None]),
        0,
        400,
        |_| [0.0; 3],
    );
    // omega(t) = -(1/J) int Td: exact for the piecewise-constant parts (RK4 is exact for
    // polynomials), to 1e-9 for the sine.
    let j = 0.255;
    for s in &samples {
        let t = s.t_ns as f64 * 1e-9;
        let step = 0.5 * (t - 0.1).max(0.0);
        let pulse = -(t.min(0.3) - 0.2).max(0.0);
        let sine = 0.2 * (1.0 - (2.0 * PI * 5.0 * t).cos()) / (2.0 * PI * 5.0);
        let want = -(step + pulse + sine) / j;
        let x = axis(s, Axis::A);
        assert!(
            (x.rate_rad_s - want).abs() < 1e-9,
            "t {t}: {} vs {want}",
            x.rate_rad_s
        );
    }
}

#[test]
fn tilted_azimuth_imbalance_settles_at_the_heavy_side() {
    // Tg = m g lc sin(gamma) sin(theta - theta0): theta0 is a stable equilibrium.
    let mut p = physical_params(Drive::Voltage);
    // Critical damping: bv = 2 sqrt(K J), K = m g lc sin(gamma) = 0.245 N m.
    p.friction.static_nm = 0.0;
    p.friction.coulomb_nm = 0.0;
    p.motor.ke_v_s_per_rad = 0.0;
    p.friction.viscous_nm_s_per_rad = 2.0 * (0.05 * 9.80665 * 0.5 * 0.255_f64).sqrt();
    // (no Karnopp band: inside it the friction only balances the net torque, up to Ts = 0).
    p.friction.stick_band_rad_s = 0.0;
    p.imbalance = Imbalance::TiltedAzimuth {
        m_lc_kg_m: 0.05,
        gamma_base_deg: 30.0,
        theta0_deg: 20.0,
    };
    let samples = run(
        &config(10_000, 0.0, [Some(physical_axis(p)), None, None]),
        0,
        20_000,
        |_| [0.0; 3],
    );
    let last = axis(samples.last().unwrap(), Axis::A);
    assert!(
        (last.angle_rad - 20.0_f64.to_radians()).abs() < 1e-6,
        "{}",
        last.angle_rad
    );
}

// (f) sensor quantisation.
#[test]
fn encoder_and_gyro_readings_are_quantised() {
    let mut params = reference_axis(paper());
    params.sensors.encoder.enabled = true;
    params.sensors.gyro.enabled = true;
    params.sensors.gyro.noise_dps = 0.002;
    params.initial_angle_deg = 1.234_567;
    let q = (360.0 / f64::from(1u32 << 19)).to_radians();
    let qw = (100.0 / f64::from(1u32 << 22)).to_radians();
    let samples = run(
        &config(10_000, 0.0, [Some(params), None, None]),
        9,
        1000,
        test_command,
    );
    for s in &samples {
        let x = axis(s, Axis::A);
        assert_eq!(x.measured_angle_rad, x.encoder_counts as f64 * q);
        assert_eq!((x.measured_angle_rad / q).round() * q, x.measured_angle_rad);
        assert!((x.measured_angle_rad - x.angle_rad).abs() <= 0.5 * q * (1.0 + 1e-12));
        assert_eq!(x.measured_rate_rad_s, x.gyro_lsb as f64 * qw);
        // 0.002 deg/s noise: 10 sigma plus one LSB.
        assert!(
            (x.measured_rate_rad_s - x.rate_rad_s).abs() <= 0.02_f64.to_radians() + qw,
            "{x:?}"
        );
    }
}

// (h) parameter validation.
#[test]
fn invalid_parameters_name_the_field() {
    fn field_of(p: AxisPlantParams) -> String {
        match Plant::new(&config(10_000, 0.0, [None, Some(p), None]), 0) {
            Err(PlantError::Param { axis, field, .. }) => {
                assert_eq!(axis, "R");
                field
            }
            other => panic!("expected a Param error, got {other:?}"),
        }
    }
    let mut r = reference_params(paper());
    r.j0_kg_m2 = 0.0;
    assert_eq!(
        field_of(reference_axis_with(r)),
        "dynamics.reference.j0_kg_m2"
    );
    let mut r = reference_params(paper());
    r.phi_max = -1.0;
    assert_eq!(
        field_of(reference_axis_with(r)),
        "dynamics.reference.phi_max"
    );

    let mut p = physical_params(Drive::Voltage);
    p.motor.resistance_ohm = 0.0;
    assert_eq!(
        field_of(physical_axis(p)),
        "dynamics.physical.motor.resistance_ohm"
    );
    let mut p = physical_params(Drive::Voltage);
    p.motor.inductance_h = -1e-3;
    assert_eq!(
        field_of(physical_axis(p)),
        "dynamics.physical.motor.inductance_h"
    );
    let mut p = physical_params(Drive::Voltage);
    p.friction.static_nm = 0.2;
    assert_eq!(
        field_of(physical_axis(p)),
        "dynamics.physical.friction.static_nm"
    );
    let mut p = physical_params(Drive::Voltage);
    p.friction.coulomb_nm = f64::NAN;
    assert_eq!(
        field_of(physical_axis(p)),
        "dynamics.physical.friction.coulomb_nm"
    );
    let p = physical_params(Drive::Current {
        gain_a_per_u: 0.1,
        bandwidth_hz: 0.0,
    });
    assert_eq!(
        field_of(physical_axis(p)),
        "dynamics.physical.motor.drive.current.bandwidth_hz"
    );

    let mut a = reference_axis(paper());
    a.travel_limit_deg = Some(0.0);
    assert_eq!(field_of(a), "travel_limit_deg");
    let mut a = reference_axis(paper());
    a.travel_limit_deg = Some(80.0);
    a.initial_angle_deg = 81.0;
    assert_eq!(field_of(a), "initial_angle_deg");
    let mut a = reference_axis(paper());
    a.sensors.gyro.enabled = true;
    a.sensors.gyro.noise_dps = -1.0;
    assert_eq!(field_of(a), "sensors.gyro.noise_dps");

    // The message carries the field too.
    let mut p = physical_params(Drive::Voltage);
    p.motor.resistance_ohm = -2.0;
    let err = Plant::new(
        &config(10_000, 0.0, [Some(physical_axis(p)), None, None]),
        0,
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("axis A") && err.contains("dynamics.physical.motor.resistance_ohm"),
        "{err}"
    );
}

fn reference_axis_with(p: ReferencePlantParams) -> AxisPlantParams {
    AxisPlantParams {
        dynamics: PlantModel::Reference(p),
        ..reference_axis(ReferenceDisturbance::None)
    }
}

#[test]
fn initial_angle_sets_theta0() {
    let mut a = reference_axis(ReferenceDisturbance::None);
    a.initial_angle_deg = -12.5;
    let mut plant = Plant::new(&config(10_000, 0.0, [Some(a), None, None]), 0).unwrap();
    let s = plant.measure();
    assert_eq!(s.axes[0].unwrap().angle_rad, (-12.5_f64).to_radians());
    assert_eq!(s.k, 0);
    plant.step([0.0; 3]);
    assert_eq!(plant.measure().t_ns, PERIOD_NS);
}

/// The reference plant with the exact zero-order-hold integrator agrees with RK4 (sub-steps
/// of 10 us and of 1 us) to within rounding over 3 s of a varying command, the paper
/// disturbance (its three sinusoids and its step at 0.6 s) and an inertia deviation; RK4's
/// own error shrinks towards the exact solution as its step does.
#[test]
fn the_exact_integrator_agrees_with_rk4_under_the_paper_disturbance() {
    let with = |integrator| {
        let mut p = reference_params(paper());
        p.integrator = integrator;
        AxisPlantParams {
            dynamics: PlantModel::Reference(p),
            ..reference_axis(paper())
        }
    };
    let u = |k: u64| {
        let t = k as f64 * 1e-3;
        [3.0 * (5.0 * t).sin() + 1.0, 0.0, 0.0]
    };
    let run_with = |integrator, step_ns| {
        run(
            &config(step_ns, 0.15, [Some(with(integrator)), None, None]),
            7,
            3000,
            u,
        )
    };
    let exact = run_with(Integrator::Exact, 10_000);
    let max_diff = |a: &[PlantSample], b: &[PlantSample]| {
        a.iter()
            .zip(b)
            .map(|(x, y)| {
                let (x, y) = (axis(x, Axis::A), axis(y, Axis::A));
                (
                    (x.angle_rad - y.angle_rad).abs(),
                    (x.rate_rad_s - y.rate_rad_s).abs(),
                )
            })
            .fold((0.0f64, 0.0f64), |m, d| (m.0.max(d.0), m.1.max(d.1)))
    };
    let (th10, w10) = max_diff(&exact, &run_with(Integrator::Rk4, 10_000));
    let (th1, w1) = max_diff(&exact, &run_with(Integrator::Rk4, 1_000));
    // The angle reaches tens of rad here: agreement to 1e-9 rad is to about 1e-10 relative.
    assert!(
        th10 < 1e-9 && w10 < 1e-7,
        "RK4 10 us: {th10} rad, {w10} rad/s"
    );
    assert!(th1 < 1e-9 && w1 < 1e-8, "RK4 1 us: {th1} rad, {w1} rad/s");
    let end = axis(&exact[3000], Axis::A);
    assert!(
        end.angle_rad.abs() > 1.0,
        "the command moved the axis: {end:?}"
    );
    // The exact integrator ignores the sub-step (but for the rounding of t_k = n h/2).
    let (th, w) = max_diff(&exact, &run_with(Integrator::Exact, 1_000));
    assert!(th < 1e-11 && w < 1e-11, "{th} rad, {w} rad/s");
    eprintln!(
        "exact vs RK4: 10 us {th10:.2e} rad {w10:.2e} rad/s; 1 us {th1:.2e} rad {w1:.2e} rad/s"
    );
}

/// Three axes like `scenarios/three-axis-scan.json`'s (current loops of 1.5 kHz, a tilted
/// imbalance under base motion, a sine and a step of Td, stick-slip) and a voltage-driven
/// pitch axis against its stops, on the given integrators.
fn fast_test_axes(integrator: PhysicalIntegrator) -> [Option<AxisPlantParams>; 3] {
    let current = |gain_a_per_u| Drive::Current {
        gain_a_per_u,
        bandwidth_hz: 1500.0,
    };
    let mut a = physical_params(current(3.75));
    a.imbalance = Imbalance::TiltedAzimuth {
        m_lc_kg_m: 0.03,
        gamma_base_deg: 5.0,
        theta0_deg: 30.0,
    };
    a.base_motion = Some(BaseMotion {
        rate_amplitude_dps: 2.0,
        freq_hz: 0.5,
        accel_amplitude_m_s2: 0.5,
    });
    let mut r = physical_params(current(1.764706));
    r.j0_kg_m2 = 0.12;
    r.disturbances = vec![
        TorqueDisturbance::Sine {
            amplitude_nm: 0.3,
            freq_hz: 1.0,
            phase_rad: 0.0,
        },
        TorqueDisturbance::Step {
            start_s: 1.5,
            torque_nm: 0.2,
        },
    ];
    let mut p = physical_params(Drive::Voltage);
    p.j0_kg_m2 = 0.05;
    p.imbalance = Imbalance::Pitch { m_lc_kg_m: 0.02 };
    let with = |mut q: PhysicalPlantParams, stops: Option<f64>| {
        q.integrator = integrator;
        Some(AxisPlantParams {
            travel_limit_deg: stops,
            ..physical_axis(q)
        })
    };
    [with(a, None), with(r, None), with(p, Some(45.0))]
}

/// `PhysicalIntegrator::Fast` (the current loop in closed form, 100 us sub-steps) against
/// RK4 at 10 us on the same open-loop command (reversals through the stick band, saturation,
/// the pitch axis into its stop): the largest state difference over 4 s, next to RK4's own
/// at 10 us against 2.5 us. The bound is docs/performance.md's stated tolerance.
#[test]
fn the_fast_physical_integrator_stays_within_its_stated_tolerance_of_rk4() {
    let u = |k: u64| {
        let t = k as f64 * 1e-3;
        let a = 2.0 * (2.0 * PI * 0.5 * t).sin() + 0.5 * (2.0 * PI * 7.0 * t).sin();
        [
            a,
            0.4 * (2.0 * PI * 1.0 * t).sin(),
            6.0 * (2.0 * PI * 0.7 * t).sin(),
        ]
    };
    let go = |integrator, step_ns| {
        run(
            &config(step_ns, 0.0, fast_test_axes(integrator)),
            3,
            4000,
            u,
        )
    };
    let fine = go(PhysicalIntegrator::Rk4, 2_500);
    let rk4 = go(PhysicalIntegrator::Rk4, 10_000);
    let fast = go(PhysicalIntegrator::Fast, 10_000);
    let diff = |a: &[PlantSample], b: &[PlantSample], ax: Axis| {
        a.iter().zip(b).fold([0.0f64; 3], |m, (x, y)| {
            let (x, y) = (axis(x, ax), axis(y, ax));
            [
                m[0].max((x.angle_rad - y.angle_rad).abs()),
                m[1].max((x.rate_rad_s - y.rate_rad_s).abs()),
                m[2].max((x.current_a - y.current_a).abs()),
            ]
        })
    };
    let mut moved = 0.0f64;
    for ax in [Axis::A, Axis::R, Axis::P] {
        let own = diff(&fine, &rk4, ax);
        let d = diff(&rk4, &fast, ax);
        eprintln!("{ax:?}: fast - rk4 {d:?}; rk4 10 us - 2.5 us {own:?} (rad, rad/s, A)");
        // docs/performance.md's tolerance: 3e-4 rad, 5e-4 rad/s, 0.05 A (of 5 A).
        assert!(
            d[0] <= 3e-4 && d[1] <= 5e-4 && d[2] <= 0.05,
            "{ax:?}: fast - rk4 {d:?}"
        );
        moved = moved.max(d[0]);
    }
    // The current loops' current in closed form: as close to RK4's as RK4's to itself.
    for ax in [Axis::A, Axis::R] {
        assert!(diff(&rk4, &fast, ax)[2] <= 1e-9, "{ax:?}");
    }
    // The fast path ran (not RK4's sub-steps again), over a command that moved the axes,
    // stuck the roll axis and put the pitch axis at its stop.
    assert!(moved > 0.0, "fast and rk4 agree bit for bit");
    let seen = |ax, bit| fast.iter().any(|s| axis(s, ax).status & bit != 0);
    assert!(seen(Axis::R, status::STUCK), "the roll axis never stuck");
    assert!(
        seen(Axis::P, status::AT_STOP),
        "the pitch axis never reached its stop"
    );
    let end = |ax| axis(&rk4[4000], ax).angle_rad.abs();
    assert!(end(Axis::A) > 1.0 && end(Axis::R) > 0.1, "the axes moved");
}

/// One fast axis among RK4 ones: each axis is integrated on its own grid, the RK4 axes bit for
/// bit as in an all-RK4 plant and the fast one as in an all-fast plant (the axes are
/// independent, so running them one after the other changes nothing).
#[test]
fn a_fast_axis_beside_rk4_axes_changes_none_of_them() {
    let u = |k: u64| {
        let t = k as f64 * 1e-3;
        [
            2.0 * (3.0 * t).sin(),
            0.4 * (5.0 * t).cos(),
            6.0 * (2.0 * t).sin(),
        ]
    };
    let go = |axes| run(&config(10_000, 0.0, axes), 5, 1500, u);
    let rk4 = go(fast_test_axes(PhysicalIntegrator::Rk4));
    let fast = go(fast_test_axes(PhysicalIntegrator::Fast));
    let mut mixed_axes = fast_test_axes(PhysicalIntegrator::Rk4);
    mixed_axes[0] = fast_test_axes(PhysicalIntegrator::Fast)[0].clone();
    let mixed = go(mixed_axes);
    for (k, m) in mixed.iter().enumerate() {
        assert_eq!(axis(m, Axis::A), axis(&fast[k], Axis::A), "A at {k}");
        assert_eq!(axis(m, Axis::R), axis(&rk4[k], Axis::R), "R at {k}");
        assert_eq!(axis(m, Axis::P), axis(&rk4[k], Axis::P), "P at {k}");
    }
    assert_ne!(axis(&fast[1500], Axis::A), axis(&rk4[1500], Axis::A));
}

/// A voltage drive under the fast integrator keeps RK4 stable on its current (`h R / L <=
/// 1/2`): with L = 0.1 mH (R/L = 54,500 1/s) that asks for more sub-steps than the run's
/// 100, so the axis is RK4's bit for bit; with the datasheet's 3.57 mH it takes 100 us.
#[test]
fn the_fast_integrator_keeps_a_stiff_voltage_drive_on_the_run_s_sub_steps() {
    let with = |inductance_h, integrator| {
        let mut p = physical_params(Drive::Voltage);
        p.motor.inductance_h = inductance_h;
        p.integrator = integrator;
        [Some(physical_axis(p)), None, None]
    };
    let u = |k: u64| [8.0 * (k as f64 * 4e-3).sin(), 0.0, 0.0];
    let go = |axes| run(&config(10_000, 0.0, axes), 1, 800, u);
    let stiff_rk4 = go(with(1e-4, PhysicalIntegrator::Rk4));
    let stiff_fast = go(with(1e-4, PhysicalIntegrator::Fast));
    assert_eq!(stiff_rk4, stiff_fast);
    let end = axis(&stiff_fast[800], Axis::A);
    assert!(
        end.current_a.is_finite() && end.angle_rad.abs() > 1e-3,
        "{end:?}"
    );
    let rk4 = go(with(3.57e-3, PhysicalIntegrator::Rk4));
    let fast = go(with(3.57e-3, PhysicalIntegrator::Fast));
    assert_ne!(rk4, fast, "the datasheet motor takes the fast sub-steps");
}
