//! Property tests of the min/max envelope.
#![allow(clippy::disallowed_methods)] // expected values in std maths: tolerances, not seeded results

use plots::Decimator;
use proptest::prelude::*;

/// Values: mostly finite, sometimes NaN or infinite.
fn value() -> impl Strategy<Value = f64> {
    prop_oneof![
        8 => -1e6f64..1e6,
        1 => Just(f64::NAN),
        1 => prop_oneof![Just(f64::INFINITY), Just(f64::NEG_INFINITY)],
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn envelope_keeps_extremes(
        t_start in -100.0f64..100.0,
        width in 0.0f64..1000.0,
        buckets in 1usize..64,
        // Times as fractions of the interval, some outside it.
        samples in prop::collection::vec((-0.2f64..1.2, value()), 0..2000),
        sorted in any::<bool>(),
    ) {
        let t_end = t_start + width;
        let mut samples: Vec<(f64, f64)> = samples
            .into_iter()
            .map(|(f, v)| (t_start + f * width, v))
            .collect();
        if sorted {
            samples.sort_by(|a, b| a.0.total_cmp(&b.0));
        }

        let mut d = Decimator::new(t_start, t_end, buckets);
        for &(t, v) in &samples {
            d.push(t, v);
        }
        let pts = d.points();

        let finite: Vec<f64> = samples.iter().map(|s| s.1).filter(|v| v.is_finite()).collect();
        prop_assert_eq!(d.accepted() as usize, finite.len());
        prop_assert_eq!(d.skipped() as usize, samples.len() - finite.len());
        prop_assert!(pts.len() <= 2 * buckets, "{} points for {} buckets", pts.len(), buckets);
        prop_assert!(pts.windows(2).all(|w| w[0].0 <= w[1].0), "times not ordered: {:?}", pts);
        prop_assert!(pts.iter().all(|p| p.0.is_finite() && p.1.is_finite()));

        if finite.is_empty() {
            prop_assert!(pts.is_empty());
        } else {
            let true_min = finite.iter().copied().fold(f64::INFINITY, f64::min);
            let true_max = finite.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let env_min = pts.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
            let env_max = pts.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max);
            prop_assert_eq!(env_min, true_min);
            prop_assert_eq!(env_max, true_max);
        }

        // Every output point is one of the pushed samples.
        for p in &pts {
            prop_assert!(samples.iter().any(|s| s.0 == p.0 && s.1 == p.1), "{:?} not pushed", p);
        }
    }
}

#[test]
fn five_million_samples_constant_output() {
    let mut d = Decimator::new(0.0, 3600.0, 1500);
    for i in 0..5_000_000u32 {
        let t = f64::from(i) * 3600.0 / 5e6;
        d.push(
            t,
            (t * 0.01).sin() + if i % 100_000 == 0 { 5.0 } else { 0.0 },
        );
    }
    let pts = d.points();
    assert!(pts.len() <= 3000);
    let max = pts.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max);
    assert!(max > 5.0, "spikes survive decimation");
}
