//! Streaming min/max envelope decimation.

/// One bucket's extremes: (time, value) of the minimum and of the maximum.
#[derive(Debug, Clone, Copy)]
struct Extremes {
    min: (f64, f64),
    max: (f64, f64),
}

/// Streaming min/max envelope: reduces any number of samples over
/// `[t_start, t_end]` to at most 2 points per bucket (the bucket's minimum and
/// maximum, in time order), in memory fixed by the bucket count.
///
/// The interval is split into `buckets` equal time buckets. Samples before
/// `t_start` fall into the first bucket and samples after `t_end` into the last,
/// so no finite sample is lost and output times stay non-decreasing. Samples
/// whose time or value is NaN or infinite are skipped and counted
/// ([`Decimator::skipped`]).
#[derive(Debug, Clone)]
pub struct Decimator {
    t_start: f64,
    /// Buckets per second; 0 when the interval is empty (everything in bucket 0).
    scale: f64,
    buckets: Vec<Option<Extremes>>,
    accepted: u64,
    skipped: u64,
}

impl Decimator {
    /// A decimator over `[t_start_s, t_end_s]` with `buckets` time buckets
    /// (at least 1). An empty, reversed or non-finite interval puts every sample
    /// into one bucket.
    pub fn new(t_start_s: f64, t_end_s: f64, buckets: usize) -> Self {
        let n = buckets.max(1);
        let width = t_end_s - t_start_s;
        let scale = if t_start_s.is_finite() && width.is_finite() && width > 0.0 {
            n as f64 / width
        } else {
            0.0
        };
        Self {
            t_start: if t_start_s.is_finite() {
                t_start_s
            } else {
                0.0
            },
            scale,
            buckets: vec![None; n],
            accepted: 0,
            skipped: 0,
        }
    }

    /// Add one sample. Non-finite times or values are skipped and counted.
    pub fn push(&mut self, t_s: f64, v: f64) {
        if !t_s.is_finite() || !v.is_finite() {
            self.skipped += 1;
            return;
        }
        self.accepted += 1;
        let idx = self.bucket_of(t_s);
        let sample = (t_s, v);
        match &mut self.buckets[idx] {
            slot @ None => {
                *slot = Some(Extremes {
                    min: sample,
                    max: sample,
                })
            }
            Some(e) => {
                // Ties keep the earliest sample, so the result does not depend on
                // push order within equal values more than necessary.
                if v < e.min.1 || (v == e.min.1 && t_s < e.min.0) {
                    e.min = sample;
                }
                if v > e.max.1 || (v == e.max.1 && t_s < e.max.0) {
                    e.max = sample;
                }
            }
        }
    }

    fn bucket_of(&self, t_s: f64) -> usize {
        let last = self.buckets.len() - 1;
        let pos = (t_s - self.t_start) * self.scale;
        if pos.is_nan() || pos <= 0.0 {
            0
        } else {
            // `as` saturates for huge values; clamp to the last bucket.
            (pos.floor() as usize).min(last)
        }
    }

    /// The envelope: per non-empty bucket its minimum and maximum sample in time
    /// order (one point when they are the same sample). At most `2 * buckets`
    /// points, times non-decreasing.
    pub fn points(&self) -> Vec<(f64, f64)> {
        let mut out = Vec::with_capacity(2 * self.buckets.iter().flatten().count());
        for e in self.buckets.iter().flatten() {
            let (first, second) = if e.max.0 < e.min.0 {
                (e.max, e.min)
            } else {
                (e.min, e.max)
            };
            out.push(first);
            if second != first {
                out.push(second);
            }
        }
        out
    }

    /// Number of buckets.
    pub fn buckets(&self) -> usize {
        self.buckets.len()
    }

    /// Number of finite samples taken into the envelope.
    pub fn accepted(&self) -> u64 {
        self.accepted
    }

    /// Number of samples skipped because their time or value was NaN or infinite.
    pub fn skipped(&self) -> u64 {
        self.skipped
    }
}

#[cfg(test)]
#[allow(clippy::disallowed_methods)] // expected values in std maths, with tolerances
mod tests {
    use super::*;

    #[test]
    fn empty_gives_no_points() {
        let d = Decimator::new(0.0, 1.0, 10);
        assert!(d.points().is_empty());
        assert_eq!(d.buckets(), 10);
    }

    #[test]
    fn zero_buckets_means_one() {
        let mut d = Decimator::new(0.0, 1.0, 0);
        d.push(0.5, 1.0);
        d.push(0.6, -1.0);
        assert_eq!(d.buckets(), 1);
        assert_eq!(d.points(), vec![(0.5, 1.0), (0.6, -1.0)]);
    }

    #[test]
    fn min_max_in_time_order() {
        let mut d = Decimator::new(0.0, 2.0, 2);
        for (t, v) in [(0.1, 5.0), (0.2, -3.0), (0.3, 1.0), (1.5, 7.0)] {
            d.push(t, v);
        }
        assert_eq!(d.points(), vec![(0.1, 5.0), (0.2, -3.0), (1.5, 7.0)]);
    }

    #[test]
    fn non_finite_are_counted_and_out_of_range_kept() {
        let mut d = Decimator::new(0.0, 1.0, 4);
        d.push(0.5, f64::NAN);
        d.push(f64::NAN, 1.0);
        d.push(0.5, f64::INFINITY);
        d.push(-10.0, 2.0);
        d.push(10.0, 3.0);
        assert_eq!(d.skipped(), 3);
        assert_eq!(d.accepted(), 2);
        assert_eq!(d.points(), vec![(-10.0, 2.0), (10.0, 3.0)]);
    }

    #[test]
    fn degenerate_interval_uses_one_bucket() {
        let mut d = Decimator::new(1.0, 1.0, 8);
        d.push(1.0, 1.0);
        d.push(5.0, 9.0);
        d.push(3.0, -1.0);
        assert_eq!(d.points(), vec![(3.0, -1.0), (5.0, 9.0)]);
    }

    #[test]
    fn million_samples_reduce() {
        let mut d = Decimator::new(0.0, 10.0, 1000);
        for i in 0..1_000_000 {
            let t = f64::from(i) * 1e-5;
            d.push(t, (t * 7.0).sin());
        }
        let p = d.points();
        assert!(p.len() <= 2000);
        assert!(p.len() >= 1000);
    }
}
