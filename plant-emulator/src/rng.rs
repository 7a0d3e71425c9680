//! Portable seeded random streams (spec section 7).
//!
//! Every random quantity of the plant comes from a ChaCha8 stream keyed by the run's seed
//! (`ChaCha8Rng::seed_from_u64(seed)`) and selected by a stream number
//! `stream = 8 * axis_index + purpose`, so each (axis, purpose) pair is independent of the
//! others: enabling the gyro noise of one axis does not shift the disturbance draws of any axis.
//! ChaCha8 is specified bit for bit, and the normal draws are Box-Muller with the pure-Rust
//! `libm` crate's `log`, `sqrt` and `cos` (never the system's maths library, whose results
//! depend on the CPU it runs on: glibc picks FMA code paths at run time), so the same seed
//! gives the same sequence on every CPU. (Until 2026-12 the draws were `rand_distr`'s
//! ziggurat, which calls the system `exp`/`ln` through `num-traits`.)

use crate::Axis;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// What a stream is used for; the value is the low 3 bits of the stream number.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Purpose {
    /// `r_k ~ U[0,1)` of the reference disturbance `delta_add = 1 + r_k` (spec section 2).
    ReferenceDisturbance = 0,
    /// White rate noise `n ~ N(0, sigma_n)` of the gyro (spec section 10.4).
    GyroNoise = 1,
    /// Increments of the gyro bias random walk (spec section 10.4).
    GyroBiasWalk = 2,
}

/// One independent random stream.
#[derive(Debug, Clone)]
pub(crate) struct Stream {
    rng: ChaCha8Rng,
}

impl Stream {
    /// The stream of `(axis, purpose)` for `seed`: ChaCha8 keyed by `seed_from_u64(seed)`,
    /// stream number `8 * axis.index() + purpose`.
    pub(crate) fn new(seed: u64, axis: Axis, purpose: Purpose) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(8 * axis.index() as u64 + purpose as u64);
        Self { rng }
    }

    /// `r ~ U[0, 1)` (53-bit resolution).
    pub(crate) fn uniform01(&mut self) -> f64 {
        self.rng.random::<f64>()
    }

    /// `z ~ N(0, 1)`: [`standard_normal`] on this stream.
    pub(crate) fn standard_normal(&mut self) -> f64 {
        standard_normal(&mut self.rng)
    }
}

/// A standard normal draw by Box-Muller on two uniform draws `u1, u2` of `rng`:
/// `z = sqrt(-2 ln(1 - u1)) cos(2 pi u2)`, `u1, u2 ~ U[0, 1)` (so `1 - u1` is in `(0, 1]`).
///
/// Portable bit for bit: the maths is the pure-Rust `libm` crate's, the same on every CPU.
pub fn standard_normal<R: Rng + ?Sized>(rng: &mut R) -> f64 {
    let u1: f64 = 1.0 - rng.random::<f64>();
    let u2: f64 = rng.random::<f64>();
    libm::sqrt(-2.0 * libm::log(u1)) * libm::cos(2.0 * std::f64::consts::PI * u2)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_sequence_and_streams_are_independent() {
        let mut a = Stream::new(42, Axis::R, Purpose::GyroNoise);
        let mut b = Stream::new(42, Axis::R, Purpose::GyroNoise);
        let mut c = Stream::new(42, Axis::R, Purpose::GyroBiasWalk);
        let mut d = Stream::new(43, Axis::R, Purpose::GyroNoise);
        let xa: Vec<f64> = (0..64).map(|_| a.standard_normal()).collect();
        let xb: Vec<f64> = (0..64).map(|_| b.standard_normal()).collect();
        let xc: Vec<f64> = (0..64).map(|_| c.standard_normal()).collect();
        let xd: Vec<f64> = (0..64).map(|_| d.standard_normal()).collect();
        assert_eq!(xa, xb);
        assert_ne!(xa, xc);
        assert_ne!(xa, xd);
    }

    #[test]
    fn uniform_is_in_unit_interval_with_sane_mean() {
        let mut s = Stream::new(7, Axis::A, Purpose::ReferenceDisturbance);
        let n = 100_000;
        let mut sum = 0.0;
        for _ in 0..n {
            let r = s.uniform01();
            assert!((0.0..1.0).contains(&r));
            sum += r;
        }
        let mean = sum / f64::from(n);
        assert!((mean - 0.5).abs() < 0.01, "mean {mean}");
    }

    #[test]
    fn normal_has_unit_variance() {
        let mut s = Stream::new(7, Axis::P, Purpose::GyroNoise);
        let n = 100_000;
        let (mut m1, mut m2) = (0.0, 0.0);
        for _ in 0..n {
            let z = s.standard_normal();
            m1 += z;
            m2 += z * z;
        }
        let mean = m1 / f64::from(n);
        let var = m2 / f64::from(n) - mean * mean;
        assert!(mean.abs() < 0.02, "mean {mean}");
        assert!((var - 1.0).abs() < 0.02, "var {var}");
    }
}
