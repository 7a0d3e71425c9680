//! Tracking metrics of spec section 6, computed from the 1 ms samples of the true state.
//!
//! All errors are `e1 = theta - theta_d` and `e2 = theta' - theta_d'` of the plant's true
//! state at `t_k` (not the sensor readings), reported in deg and deg/s. Windows are selected
//! on the integer sample times `t_k = k Ts` in ns, so no rounding decides membership.

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use controller::{Reference, StepPlateau};

use crate::doc::MetricWindows;

const DEG: f64 = 180.0 / std::f64::consts::PI;

/// Reads an f64 metric that JSON holds as `null` when it is undefined (serde_json writes NaN
/// as `null`), so a report can be read back.
fn f64_or_nan<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// One sample of one axis as the metrics need it.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MetricSample {
    pub t_ns: u64,
    pub ref_rad: f64,
    pub ref_rad_s: f64,
    pub angle_rad: f64,
    pub rate_rad_s: f64,
}

impl MetricSample {
    fn t_s(&self) -> f64 {
        self.t_ns as f64 * 1e-9
    }
    fn e1_deg(&self) -> f64 {
        (self.angle_rad - self.ref_rad) * DEG
    }
    fn e2_dps(&self) -> f64 {
        (self.rate_rad_s - self.ref_rad_s) * DEG
    }
}

/// The four error figures over a window.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ErrorFigures {
    /// `max |e1|`, deg.
    #[serde(deserialize_with = "f64_or_nan")]
    pub pos_mae_deg: f64,
    /// Sample standard deviation (n-1, mean removed) of e1, deg.
    #[serde(deserialize_with = "f64_or_nan")]
    pub pos_rms_deg: f64,
    /// `max |e2|`, deg/s.
    #[serde(deserialize_with = "f64_or_nan")]
    pub spd_mae_dps: f64,
    /// Sample standard deviation (n-1) of e2, deg/s.
    #[serde(deserialize_with = "f64_or_nan")]
    pub spd_rms_dps: f64,
}

/// Case 1 (sine) metrics of one axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SineMetrics {
    #[serde(flatten)]
    pub window: ErrorFigures,
    /// First sample time t_c with `|e1| <= band` for every sample in `[t_c, pre_disturbance_end)`;
    /// `null` when there is none.
    pub convergence_s: Option<f64>,
    /// `phase(theta_d) - phase(theta)` of the least-squares fits on
    /// `[sin(w t), cos(w t), 1]` over the window, rad, in (-pi, pi].
    #[serde(deserialize_with = "f64_or_nan")]
    pub phase_lag_rad: f64,
    /// The four error figures over `[window_start, pre_disturbance_end)`.
    pub pre_disturbance: ErrorFigures,
}

/// Case 2 metrics of one plateau.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PlateauMetrics {
    #[serde(deserialize_with = "f64_or_nan")]
    pub amplitude_deg: f64,
    /// `t(first theta >= 0.9 A) - t(first theta >= 0.1 A)`, s; `null` if never reached.
    pub rise_s: Option<f64>,
    /// From t0 to the first sample after the last sample outside the 2 % band, s;
    /// `null` when the last sample of the plateau is still outside.
    pub settling_s: Option<f64>,
    /// `max(0, (max theta - A)/A) 100`, %.
    #[serde(deserialize_with = "f64_or_nan")]
    pub overshoot_pct: f64,
    /// Sample standard deviation (n-1) of e1 over the last 0.1 s of the plateau, deg.
    pub ss_rms_deg: Option<f64>,
    /// The same over `[t0 + settling_s, end]`, deg; `null` if not settled or under 2 samples.
    pub ss_rms_from_settle_deg: Option<f64>,
}

/// Case 2 metrics of one axis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepMetrics {
    pub steps: Vec<PlateauMetrics>,
}

/// The metrics of one axis, by the kind of its reference.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum AxisMetrics {
    Sine(SineMetrics),
    Steps(StepMetrics),
    /// A hold: the four error figures over the window.
    Hold(ErrorFigures),
}

/// The metric names a gate may use for an axis with this reference (first path segment).
pub fn metric_names(reference: &Reference) -> &'static [&'static str] {
    match reference {
        Reference::Sine { .. } => &[
            "pos_mae_deg",
            "pos_rms_deg",
            "spd_mae_dps",
            "spd_rms_dps",
            "convergence_s",
            "phase_lag_rad",
            "pre_disturbance",
        ],
        Reference::Steps { .. } => &["steps"],
        Reference::Hold { .. } => &["pos_mae_deg", "pos_rms_deg", "spd_mae_dps", "spd_rms_dps"],
    }
}

fn ns(t_s: f64) -> u64 {
    (t_s * 1e9).round().max(0.0) as u64
}

/// Samples with `from <= t <= to` (`to_inclusive`) or `from <= t < to`.
fn window(samples: &[MetricSample], from_s: f64, to_s: f64, to_inclusive: bool) -> &[MetricSample] {
    let (from, to) = (ns(from_s), ns(to_s));
    let lo = samples.partition_point(|s| s.t_ns < from);
    let hi = if to_inclusive {
        samples.partition_point(|s| s.t_ns <= to)
    } else {
        samples.partition_point(|s| s.t_ns < to)
    };
    &samples[lo..hi.max(lo)]
}

/// Sample standard deviation with the n-1 denominator; `None` under two samples.
fn std_n1(xs: impl Iterator<Item = f64> + Clone) -> Option<f64> {
    let n = xs.clone().count();
    if n < 2 {
        return None;
    }
    let mean = xs.clone().sum::<f64>() / n as f64;
    let ss: f64 = xs.map(|x| (x - mean) * (x - mean)).sum();
    Some((ss / (n - 1) as f64).sqrt())
}

fn max_abs(xs: impl Iterator<Item = f64>) -> f64 {
    xs.fold(0.0, |m, x| m.max(x.abs()))
}

/// The four error figures over `w` (NaN for a window of fewer than two samples).
pub fn error_figures(w: &[MetricSample]) -> ErrorFigures {
    let e1 = w.iter().map(MetricSample::e1_deg);
    let e2 = w.iter().map(MetricSample::e2_dps);
    ErrorFigures {
        pos_mae_deg: max_abs(e1.clone()),
        pos_rms_deg: std_n1(e1).unwrap_or(f64::NAN),
        spd_mae_dps: max_abs(e2.clone()),
        spd_rms_dps: std_n1(e2).unwrap_or(f64::NAN),
    }
}

/// Phase of `c_s sin(w t) + c_c cos(w t) + c_0` fitted by least squares: `atan2(c_c, c_s)`.
fn fitted_phase(w: &[MetricSample], omega: f64, y: impl Fn(&MetricSample) -> f64) -> f64 {
    let mut ata = Matrix3::<f64>::zeros();
    let mut aty = Vector3::<f64>::zeros();
    for s in w {
        let t = s.t_s();
        let row = Vector3::new(libm::sin(omega * t), libm::cos(omega * t), 1.0);
        ata += row * row.transpose();
        aty += row * y(s);
    }
    match ata.cholesky() {
        Some(ch) => {
            let c = ch.solve(&aty);
            libm::atan2(c[1], c[0])
        }
        None => f64::NAN,
    }
}

fn wrap_pi(x: f64) -> f64 {
    let two_pi = 2.0 * std::f64::consts::PI;
    let mut y = x % two_pi;
    if y > std::f64::consts::PI {
        y -= two_pi;
    } else if y <= -std::f64::consts::PI {
        y += two_pi;
    }
    y
}

/// Sine metrics (spec section 6, Case 1) with angular frequency `omega_rad_s`.
pub fn sine_metrics(
    samples: &[MetricSample],
    duration_s: f64,
    windows: &MetricWindows,
    omega_rad_s: f64,
) -> SineMetrics {
    let w = window(samples, windows.window_start_s, duration_s, true);
    let pre = window(
        samples,
        windows.window_start_s,
        windows.pre_disturbance_end_s,
        false,
    );
    let search = window(samples, 0.0, windows.pre_disturbance_end_s, false);
    let convergence_s = match search
        .iter()
        .rposition(|s| s.e1_deg().abs() > windows.convergence_band_deg)
    {
        None => search.first().map(MetricSample::t_s),
        Some(last_out) => search.get(last_out + 1).map(MetricSample::t_s),
    };
    let phase_d = fitted_phase(w, omega_rad_s, |s| s.ref_rad);
    let phase = fitted_phase(w, omega_rad_s, |s| s.angle_rad);
    SineMetrics {
        window: error_figures(w),
        convergence_s,
        phase_lag_rad: wrap_pi(phase_d - phase),
        pre_disturbance: error_figures(pre),
    }
}

/// Step metrics (spec section 6, Case 2) of one plateau, over the samples in `[start, end]`.
pub fn plateau_metrics(samples: &[MetricSample], p: &StepPlateau) -> PlateauMetrics {
    let a_rad = p.amplitude_deg / DEG;
    let sign = if a_rad < 0.0 { -1.0 } else { 1.0 };
    let a = a_rad.abs();
    let w = window(samples, p.start_s, p.end_s, true);
    if w.is_empty() {
        // The run ended before the plateau (a shortened or interrupted run).
        return PlateauMetrics {
            amplitude_deg: p.amplitude_deg,
            rise_s: None,
            settling_s: None,
            overshoot_pct: f64::NAN,
            ss_rms_deg: None,
            ss_rms_from_settle_deg: None,
        };
    }
    let first_at = |frac: f64| {
        w.iter()
            .find(|s| s.angle_rad * sign >= frac * a)
            .map(MetricSample::t_s)
    };
    let rise_s = match (first_at(0.1), first_at(0.9)) {
        (Some(t10), Some(t90)) => Some(t90 - t10),
        _ => None,
    };
    let outside = |s: &MetricSample| (s.angle_rad - a_rad).abs() > 0.02 * a;
    let settle_idx = match w.iter().rposition(outside) {
        None => Some(0),
        Some(i) if i + 1 < w.len() => Some(i + 1),
        Some(_) => None,
    };
    let settling_s = settle_idx.map(|i| w[i].t_s() - p.start_s);
    let peak = w
        .iter()
        .map(|s| s.angle_rad * sign)
        .fold(f64::NEG_INFINITY, f64::max);
    let overshoot_pct = if a > 0.0 && peak.is_finite() {
        ((peak - a) / a).max(0.0) * 100.0
    } else {
        0.0
    };
    let last = window(samples, p.end_s - 0.1, p.end_s, true);
    let ss_rms_deg = std_n1(last.iter().map(MetricSample::e1_deg));
    let ss_rms_from_settle_deg =
        settle_idx.and_then(|i| std_n1(w[i..].iter().map(MetricSample::e1_deg)));
    PlateauMetrics {
        amplitude_deg: p.amplitude_deg,
        rise_s,
        settling_s,
        overshoot_pct,
        ss_rms_deg,
        ss_rms_from_settle_deg,
    }
}

/// The metrics of one axis whose reference is `reference`.
pub fn axis_metrics(
    samples: &[MetricSample],
    reference: &Reference,
    duration_s: f64,
    windows: &MetricWindows,
) -> AxisMetrics {
    match reference {
        Reference::Sine { freq_hz, .. } => AxisMetrics::Sine(sine_metrics(
            samples,
            duration_s,
            windows,
            2.0 * std::f64::consts::PI * freq_hz,
        )),
        Reference::Steps { plateaus, .. } => AxisMetrics::Steps(StepMetrics {
            steps: plateaus
                .iter()
                .map(|p| plateau_metrics(samples, p))
                .collect(),
        }),
        Reference::Hold { .. } => AxisMetrics::Hold(error_figures(window(
            samples,
            windows.window_start_s,
            duration_s,
            true,
        ))),
    }
}

#[cfg(test)]
#[allow(clippy::disallowed_methods)] // expected values in std maths, with tolerances
mod tests {
    use super::*;

    fn series(n: usize, f: impl Fn(f64) -> (f64, f64)) -> Vec<MetricSample> {
        (0..n)
            .map(|k| {
                let t = k as f64 * 1e-3;
                let (r, y) = f(t);
                MetricSample {
                    t_ns: k as u64 * 1_000_000,
                    ref_rad: r,
                    ref_rad_s: 0.0,
                    angle_rad: y,
                    rate_rad_s: 0.0,
                }
            })
            .collect()
    }

    #[test]
    fn phase_lag_of_a_delayed_sine_is_recovered() {
        let w = 4.0 * std::f64::consts::PI;
        let lag = 0.05;
        let s = series(2001, |t| {
            ((w * t).sin() * 0.01, (w * t - lag).sin() * 0.01 + 1e-4)
        });
        let m = sine_metrics(&s, 2.0, &MetricWindows::default(), w);
        assert!((m.phase_lag_rad - lag).abs() < 1e-9, "{}", m.phase_lag_rad);
    }

    #[test]
    fn std_uses_n_minus_one_and_removes_the_mean() {
        let xs = [1.0, 2.0, 3.0, 4.0];
        let v = std_n1(xs.iter().copied()).unwrap();
        assert!((v - (5.0f64 / 3.0).sqrt()).abs() < 1e-15);
        assert_eq!(std_n1([7.0].iter().copied()), None);
    }

    #[test]
    fn windows_are_selected_on_integer_times() {
        let s = series(2001, |_| (0.0, 0.0));
        assert_eq!(window(&s, 0.2, 2.0, true).len(), 1801);
        assert_eq!(window(&s, 0.2, 0.6, false).len(), 400);
    }

    #[test]
    fn convergence_is_after_the_last_excursion_before_the_end() {
        // |e1| = 0.01 deg until 0.1 s, 0 after.
        let s = series(1000, |t| (0.0, if t < 0.1 { 0.01 / DEG } else { 0.0 }));
        let m = sine_metrics(&s, 0.999, &MetricWindows::default(), 1.0);
        assert_eq!(m.convergence_s, Some(0.1));
        let never = series(1000, |_| (0.0, 0.01 / DEG));
        let m = sine_metrics(&never, 0.999, &MetricWindows::default(), 1.0);
        assert_eq!(m.convergence_s, None);
    }

    #[test]
    fn step_figures_of_a_first_order_response() {
        // theta = A (1 - exp(-t/tau)), tau = 0.02 s: rise 10-90 % = tau ln 9, no overshoot,
        // 2 % settling at tau ln 50.
        let a = 2.0 / DEG;
        let tau = 0.02;
        let s = series(501, |t| (a, a * (1.0 - (-t / tau).exp())));
        let p = StepPlateau {
            start_s: 0.0,
            end_s: 0.5,
            amplitude_deg: 2.0,
        };
        let m = plateau_metrics(&s, &p);
        assert!((m.rise_s.unwrap() - tau * 9f64.ln()).abs() <= 1.5e-3);
        assert!((m.settling_s.unwrap() - tau * 50f64.ln()).abs() <= 1.0e-3);
        assert_eq!(m.overshoot_pct, 0.0);
        assert!(m.ss_rms_deg.unwrap() < 1e-6);
    }

    #[test]
    fn undefined_figures_survive_a_json_round_trip() {
        let f = ErrorFigures {
            pos_mae_deg: 1.0,
            pos_rms_deg: f64::NAN,
            spd_mae_dps: 2.0,
            spd_rms_dps: f64::NAN,
        };
        let text = serde_json::to_string(&f).unwrap();
        assert!(text.contains("\"pos_rms_deg\":null"), "{text}");
        let back: ErrorFigures = serde_json::from_str(&text).unwrap();
        assert!(back.pos_rms_deg.is_nan() && back.spd_mae_dps == 2.0);
    }

    #[test]
    fn a_plateau_after_the_end_of_the_run_has_no_figures() {
        let s = series(100, |_| (0.0, 0.0));
        let p = StepPlateau {
            start_s: 1.0,
            end_s: 1.5,
            amplitude_deg: 5.0,
        };
        let m = plateau_metrics(&s, &p);
        assert_eq!((m.rise_s, m.settling_s, m.ss_rms_deg), (None, None, None));
        assert!(m.overshoot_pct.is_nan());
    }

    #[test]
    fn overshoot_and_unsettled_plateau() {
        let a = 5.0 / DEG;
        let s = series(501, |t| (a, if t < 0.5 { a * 1.1 } else { a * 1.3 }));
        let p = StepPlateau {
            start_s: 0.0,
            end_s: 0.5,
            amplitude_deg: 5.0,
        };
        let m = plateau_metrics(&s, &p);
        assert!((m.overshoot_pct - 30.0).abs() < 1e-9);
        assert_eq!(m.settling_s, None);
        assert_eq!(m.ss_rms_from_settle_deg, None);
    }
}
