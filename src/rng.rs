//! Seeded random streams.
//!
//! Every random quantity in `pmp` is drawn from a stream named by a seed and a path of
//! integers (run, episode, roll-out, ...). A stream depends on nothing else, so results
//! are the same whatever the number of threads or the order in which work is scheduled,
//! and two policies evaluated with the same seed see the same noise (common random
//! numbers).

use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Purpose tags, the first element of a stream path, so that streams for different uses
/// never coincide.
pub mod purpose {
    /// The policy-search algorithm of one learning run.
    pub const SEARCH: u64 = 1;
    /// The task noise of the roll-outs made while learning.
    pub const TRAIN_NOISE: u64 = 2;
    /// The task noise of `evaluate` roll-outs.
    pub const EVAL_NOISE: u64 = 3;
    /// The task noise of a PMP-M run's babbling roll-outs.
    pub const BABBLING: u64 = 4;
    /// Under [`EVAL_NOISE`], the roll-outs that choose a run's learned policy among its
    /// candidates (apart from the evaluation roll-outs it is then reported on).
    pub const SELECTION: u64 = 5;
    /// The task noise of a PMP-M run's demonstration roll-outs.
    pub const DEMONSTRATION: u64 = 6;
}

/// SplitMix64 finaliser: a bijective 64-bit mix.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The random stream named by `seed` and `path`.
pub fn stream(seed: u64, path: &[u64]) -> Rng {
    let mut h = mix(seed);
    for &p in path {
        h = mix(h ^ mix(p.wrapping_add(0x632B_E59B_D9B4_E019)));
    }
    Rng {
        inner: ChaCha8Rng::seed_from_u64(h),
        spare: None,
    }
}

/// A reproducible random number generator with a standard-normal sampler.
#[derive(Clone, Debug)]
pub struct Rng {
    inner: ChaCha8Rng,
    spare: Option<f64>,
}

impl Rng {
    /// A uniform number in the open interval (0, 1).
    pub fn uniform(&mut self) -> f64 {
        // 53 random bits, shifted by half an ulp so that 0 is never returned.
        ((self.inner.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }

    /// A standard normal number (Box-Muller; the second value of each pair is kept).
    pub fn normal(&mut self) -> f64 {
        if let Some(z) = self.spare.take() {
            return z;
        }
        let u1 = self.uniform();
        let u2 = self.uniform();
        let r = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (2.0 * std::f64::consts::PI * u2).sin_cos();
        self.spare = Some(r * s);
        r * c
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_are_reproducible_and_distinct() {
        let a: Vec<f64> = (0..5)
            .map({
                let mut r = stream(7, &[1, 2]);
                move |_| r.normal()
            })
            .collect();
        let b: Vec<f64> = (0..5)
            .map({
                let mut r = stream(7, &[1, 2]);
                move |_| r.normal()
            })
            .collect();
        let c: Vec<f64> = (0..5)
            .map({
                let mut r = stream(7, &[1, 3]);
                move |_| r.normal()
            })
            .collect();
        assert_eq!(a, b);
        assert_ne!(a, c);
    }

    #[test]
    fn normal_has_unit_moments() {
        let mut r = stream(1, &[]);
        let n = 200_000;
        let xs: Vec<f64> = (0..n).map(|_| r.normal()).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(mean.abs() < 0.01, "mean {mean}");
        assert!((var - 1.0).abs() < 0.01, "var {var}");
    }
}
