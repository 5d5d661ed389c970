//! Seeded randomness. One master seed per run; an episode is named by (master seed, scenario,
//! episode index), and every random process of the episode draws from its own stream keyed by
//! that name and the process (ChaCha8 for the draws of a reset, SplitMix64 per step) — never from thread order — so results are identical
//! for any thread count.
//!
//! **Common random numbers.** Each process of an episode (the setting, the ego's initial state,
//! each vehicle's initial state, each ado policy, each vehicle's observation noise, the ego
//! policy's own draws, …) has its own stream ([`Process`]), and the processes that draw per
//! step ([`StepStream`]) draw from a generator seeded by (stream, step). So what one
//! process draws never shifts another, and a process draws the same numbers at step `s`
//! whether or not it drew at earlier steps: two ego policies driving episode `k` meet the
//! same ado behaviour and the same observation noise at every step they both live through
//! (crates/scenarios/tests/crn.rs checks it).

use crate::spec::{Interval, NoiseDistribution, NoiseSpec};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use rand_xoshiro::SplitMix64;

/// The generator used everywhere: ChaCha8, portable and reproducible.
pub type Rng = ChaCha8Rng;

/// FNV-1a, 64-bit (also the hash that demonstration and model files record of their inputs).
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
        (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
    })
}

/// SplitMix64's finaliser: a bijection of `u64` that mixes every input bit into every output
/// bit; chained, it hashes tuples of words (the seed plan's and the episodes' keys).
#[inline]
pub fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Hashes a tuple of words into one (order matters).
pub fn hash_words(words: &[u64]) -> u64 {
    words
        .iter()
        .fold(0x6e65_6172_6d69_7373u64, |h, &w| mix64(h ^ mix64(w)))
}

/// A random process of an episode; each has its own stream.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Process {
    /// Whether the episode is difficult or easy.
    Setting,
    /// The ego's initial state.
    EgoStart,
    /// Vehicle `i`'s initial state.
    VehicleStart(usize),
    /// Vehicle `i`'s per-episode policy parameters (drawn at reset).
    AdoEpisode(usize),
    /// Vehicle `i`'s policy, per step.
    Ado(usize),
    /// Vehicle `i`'s observation noise, per step.
    Noise(usize),
    /// The ego policy's own draws (perturbations, sampling).
    Policy,
    /// The expert that labels demonstrations driven by another policy.
    Labeller,
    /// Which mode drives: the Random method's draws and H-ReIL's samples from its policy.
    ModeChoice,
    /// Camera `i`'s detector errors, per step.
    Detector(usize),
    /// Which situation a hard-case training episode starts from ([`crate::params::Situations`]).
    Situation,
}

impl Process {
    /// The ChaCha stream number (distinct for every process).
    fn stream(self) -> u64 {
        let (kind, i) = match self {
            Process::Setting => (0, 0),
            Process::EgoStart => (1, 0),
            Process::VehicleStart(i) => (2, i),
            Process::AdoEpisode(i) => (3, i),
            Process::Ado(i) => (4, i),
            Process::Noise(i) => (5, i),
            Process::Policy => (6, 0),
            Process::Labeller => (7, 0),
            Process::ModeChoice => (8, 0),
            Process::Detector(i) => (9, i),
            Process::Situation => (10, 0),
        };
        (kind << 32) | (i as u64 & 0xffff_ffff)
    }
}

/// An episode's name, (master seed, scenario, episode index), as the key of its streams.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct EpisodeKey {
    seed: [u8; 32],
}

impl EpisodeKey {
    /// The key of episode `episode` of `master` in `scenario`.
    pub fn new(master: u64, scenario: &str, episode: u64) -> Self {
        let base = [master, fnv1a64(scenario.as_bytes()), episode];
        let mut seed = [0u8; 32];
        for (k, chunk) in seed.chunks_exact_mut(8).enumerate() {
            let mut words = base.to_vec();
            words.push(k as u64);
            chunk.copy_from_slice(&hash_words(&words).to_le_bytes());
        }
        Self { seed }
    }

    /// The generator of `process` in this episode.
    pub fn stream(&self, process: Process) -> Rng {
        let mut rng = Rng::from_seed(self.seed);
        rng.set_stream(process.stream());
        rng
    }

    /// The per-step generator of `process` in this episode.
    pub fn step_stream(&self, process: Process) -> StepStream {
        let mut words = [0u64; 5];
        for (w, chunk) in words.iter_mut().zip(self.seed.chunks_exact(8)) {
            *w = u64::from_le_bytes(chunk.try_into().expect("8-byte chunk"));
        }
        words[4] = process.stream();
        StepStream::new(hash_words(&words))
    }
}

/// The generator of one step of a [`StepStream`]: SplitMix64, seeded afresh at every step.
pub type StepRng = SplitMix64;

/// A process that draws per step: at each step it draws from a generator seeded by a hash of
/// (stream key, step), so its draws at step `s` do not depend on how many it made before.
///
/// Why not a position in a ChaCha8 stream: repositioning ChaCha8 regenerates a 256-byte block
/// to use a few words of it, which cost about a fifth of a whole environment step.
#[derive(Clone, Debug)]
pub struct StepStream {
    key: u64,
    step: u64,
    rng: StepRng,
}

impl StepStream {
    fn new(key: u64) -> Self {
        Self {
            key,
            step: 0,
            rng: Self::seeded(key, 0),
        }
    }

    #[inline]
    fn seeded(key: u64, step: u64) -> StepRng {
        StepRng::seed_from_u64(mix64(key ^ mix64(step)))
    }

    /// The generator for `step` (seeded on the first draw of a new step; later draws of the
    /// same step continue from there).
    #[inline]
    pub fn at(&mut self, step: u64) -> &mut StepRng {
        if self.step != step {
            self.rng = Self::seeded(self.key, step);
            self.step = step;
        }
        &mut self.rng
    }
}

/// The generator for one (master seed, scenario, episode, process).
pub fn episode_rng(master: u64, scenario: &str, episode: u64, process: Process) -> Rng {
    EpisodeKey::new(master, scenario, episode).stream(process)
}

/// A uniform draw from [lo, hi]; never panics (a degenerate interval gives lo).
#[inline]
pub fn uniform<R: RngExt + ?Sized>(rng: &mut R, iv: Interval) -> f64 {
    if iv.hi > iv.lo {
        iv.lo + (iv.hi - iv.lo) * rng.random::<f64>()
    } else {
        iv.lo
    }
}

/// One draw of observation noise.
#[inline]
pub fn noise<R: RngExt + ?Sized>(rng: &mut R, spec: &NoiseSpec) -> f64 {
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
        let mut a = episode_rng(1, "x", 0, Process::Setting);
        let mut b = episode_rng(1, "x", 0, Process::Setting);
        let mut c = episode_rng(1, "x", 0, Process::Policy);
        let mut d = episode_rng(1, "y", 0, Process::Setting);
        let mut e = episode_rng(1, "x", 1, Process::Setting);
        let mut f = episode_rng(2, "x", 0, Process::Setting);
        let mut g = episode_rng(1, "x", 0, Process::Ado(1));
        let va = a.next_u64();
        assert_eq!(va, b.next_u64());
        for other in [&mut c, &mut d, &mut e, &mut f, &mut g] {
            assert_ne!(va, other.next_u64());
        }
    }

    #[test]
    fn a_step_stream_draws_the_same_at_a_step_whatever_came_before() {
        let key = EpisodeKey::new(7, "x", 3);
        let mut busy = key.step_stream(Process::Noise(0));
        let mut idle = key.step_stream(Process::Noise(0));
        for s in 0..5 {
            for _ in 0..(s * 3) {
                busy.at(s).next_u64();
            }
        }
        let a: Vec<u64> = (0..4).map(|_| busy.at(9).next_u64()).collect();
        let b: Vec<u64> = (0..4).map(|_| idle.at(9).next_u64()).collect();
        assert_eq!(a, b);
        assert_ne!(idle.at(10).next_u64(), a[0]);
    }

    #[test]
    fn uniform_stays_in_range() {
        let mut r = episode_rng(3, "x", 0, Process::Setting);
        for _ in 0..1000 {
            let v = uniform(&mut r, Interval::new(-2.0, 3.0));
            assert!((-2.0..=3.0).contains(&v));
        }
        assert_eq!(uniform(&mut r, Interval::new(1.5, 1.5)), 1.5);
    }
}
