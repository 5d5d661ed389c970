//! Seeded randomness. One master seed per run; every episode's generators are derived from
//! (master seed, scenario name, episode index) — never from thread order — so results are
//! identical for any thread count.

use crate::spec::{Interval, NoiseDistribution, NoiseSpec};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// The generator used everywhere: ChaCha8, portable and reproducible.
pub type Rng = ChaCha8Rng;

/// Which consumer a generator serves; separate streams keep the environment's draws the same
/// whatever the policy draws (common random numbers across methods).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stream {
    /// Initial states, settings, ado-car behaviour, observation noise.
    Environment = 0,
    /// The ego policy's own perturbations.
    Policy = 1,
}

/// FNV-1a of the scenario name, to separate scenarios that share a master seed.
/// FNV-1a, 64-bit (also the hash that demonstration and model files record of their inputs).
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
        (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
    })
}

/// The generator for one (master seed, scenario, episode, stream).
pub fn episode_rng(master: u64, scenario: &str, episode: u64, stream: Stream) -> Rng {
    let mut rng = Rng::seed_from_u64(master ^ fnv1a64(scenario.as_bytes()).rotate_left(17));
    rng.set_stream(episode.wrapping_mul(2).wrapping_add(stream as u64));
    rng
}

/// A uniform draw from [lo, hi]; never panics (a degenerate interval gives lo).
#[inline]
pub fn uniform(rng: &mut Rng, iv: Interval) -> f64 {
    if iv.hi > iv.lo {
        iv.lo + (iv.hi - iv.lo) * rng.random::<f64>()
    } else {
        iv.lo
    }
}

/// One draw of observation noise.
#[inline]
pub fn noise(rng: &mut Rng, spec: &NoiseSpec) -> f64 {
    let size = spec.size.get();
    if size == 0.0 {
        return 0.0;
    }
    match spec.distribution {
        NoiseDistribution::Uniform => size * (rng.random::<f64>() - 0.5),
        NoiseDistribution::Gaussian => {
            let z: f64 = StandardNormal.sample(rng);
            size * z
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng as _;

    #[test]
    fn streams_are_distinct_and_reproducible() {
        let mut a = episode_rng(1, "x", 0, Stream::Environment);
        let mut b = episode_rng(1, "x", 0, Stream::Environment);
        let mut c = episode_rng(1, "x", 0, Stream::Policy);
        let mut d = episode_rng(1, "y", 0, Stream::Environment);
        let mut e = episode_rng(1, "x", 1, Stream::Environment);
        let va = a.next_u64();
        assert_eq!(va, b.next_u64());
        assert_ne!(va, c.next_u64());
        assert_ne!(va, d.next_u64());
        assert_ne!(va, e.next_u64());
    }

    #[test]
    fn uniform_stays_in_range() {
        let mut r = episode_rng(3, "x", 0, Stream::Environment);
        for _ in 0..1000 {
            let v = uniform(&mut r, Interval::new(-2.0, 3.0));
            assert!((-2.0..=3.0).contains(&v));
        }
        assert_eq!(uniform(&mut r, Interval::new(1.5, 1.5)), 1.5);
    }
}
