//! The documented bounds of every number a flag takes, one parser per kind of number.
//!
//! Each size is checked by clap before anything runs or allocates (exit 2 with the bound in
//! the message), so no flag value can make a command abort on allocation or run for ever.
//! The bounds are generous for real use: ten times the paper's largest setting or more.

use std::fmt::Display;
use std::str::FromStr;

/// Episodes of one run, collection, evaluation or check (the paper: 80,000 demonstrations per
/// mode).
pub const MAX_EPISODES: u64 = 10_000_000;
/// Epochs of imitation training, and epochs of patience.
pub const MAX_EPOCHS: usize = 100_000;
/// Training samples per epoch.
pub const MAX_SAMPLES_PER_EPOCH: usize = 100_000_000;
/// How many times as often a keyframe is drawn as another training sample.
pub const MAX_KEYFRAME_WEIGHT: usize = 1_000;
/// Minibatch size.
pub const MAX_BATCH_SIZE: usize = 65_536;
/// Width of a hidden layer (the paper's networks: 64–256).
pub const MAX_HIDDEN_WIDTH: usize = 4_096;
/// PPO's parallel environments.
pub const MAX_NUM_ENVS: usize = 1_024;
/// PPO's steps per environment per rollout.
pub const MAX_NUM_STEPS: usize = 65_536;
/// PPO's rollout: environments × steps per rollout, the rows of its buffer.
pub const MAX_ROLLOUT: usize = 1 << 20;
/// PPO's high-level timesteps (the paper: a few 10^5).
pub const MAX_TIMESTEPS: u64 = 10_000_000_000;
/// Low-level steps per high-level decision.
pub const MAX_DECISION_STEPS: u32 = 10_000;
/// Steps `render` simulates (every one a frame of a GIF).
pub const MAX_RENDER_STEPS: u32 = 20_000;
/// Steps of a benchmark measurement.
pub const MAX_BENCH_STEPS: u64 = 10_000_000_000;
/// Samples of `bench learn`, and its observation width.
pub const MAX_BENCH_SAMPLES: usize = 100_000_000;

fn integer<T>(s: &str, lo: T, hi: T, what: &str) -> Result<T, String>
where
    T: FromStr + PartialOrd + Display + Copy,
{
    let expected = || format!("expected a whole number of {what} from {lo} to {hi}");
    let v: T = s
        .trim()
        .parse()
        .map_err(|_| format!("{}, got {s:?}", expected()))?;
    if v < lo || v > hi {
        return Err(format!("{}, got {v}", expected()));
    }
    Ok(v)
}

macro_rules! integer_flags {
    ($($(#[$doc:meta])* $name:ident: $t:ty = $lo:expr, $hi:expr, $what:literal;)*) => {
        $($(#[$doc])* pub fn $name(s: &str) -> Result<$t, String> {
            integer(s, $lo, $hi, $what)
        })*
    };
}

integer_flags! {
    /// `--episodes`: 1 to [`MAX_EPISODES`].
    episodes: u64 = 1, MAX_EPISODES, "episodes";
    /// `--demonstrations` of `reproduce`: 64 (enough to split) to [`MAX_EPISODES`].
    demonstrations: u64 = 64, MAX_EPISODES, "episodes";
    /// `--epochs`: 1 to [`MAX_EPOCHS`].
    epochs: usize = 1, MAX_EPOCHS, "epochs";
    /// `--patience`: 1 to [`MAX_EPOCHS`].
    patience: usize = 1, MAX_EPOCHS, "epochs";
    /// `--samples-per-epoch`: 1 to [`MAX_SAMPLES_PER_EPOCH`].
    samples_per_epoch: usize = 1, MAX_SAMPLES_PER_EPOCH, "samples";
    /// `--keyframe-weight`: 1 to [`MAX_KEYFRAME_WEIGHT`].
    keyframe_weight: usize = 1, MAX_KEYFRAME_WEIGHT, "times";
    /// `--batch-size`: 1 to [`MAX_BATCH_SIZE`].
    batch_size: usize = 1, MAX_BATCH_SIZE, "samples";
    /// `--trunk-hidden`, `--branch-hidden`: 1 to [`MAX_HIDDEN_WIDTH`].
    hidden_width: usize = 1, MAX_HIDDEN_WIDTH, "units";
    /// `--num-envs`: 1 to [`MAX_NUM_ENVS`].
    num_envs: usize = 1, MAX_NUM_ENVS, "environments";
    /// `--num-steps`: 1 to [`MAX_NUM_STEPS`].
    num_steps: usize = 1, MAX_NUM_STEPS, "steps";
    /// `--timesteps`: 1 to [`MAX_TIMESTEPS`].
    timesteps: u64 = 1, MAX_TIMESTEPS, "timesteps";
    /// `--decision-steps`: 1 to [`MAX_DECISION_STEPS`].
    decision_steps: u32 = 1, MAX_DECISION_STEPS, "steps";
    /// `render --steps`: 0 to [`MAX_RENDER_STEPS`].
    render_steps: u32 = 0, MAX_RENDER_STEPS, "steps";
    /// `bench … --steps`, `--timesteps`: 1 to [`MAX_BENCH_STEPS`].
    bench_steps: u64 = 1, MAX_BENCH_STEPS, "steps";
    /// `bench learn --samples`: 1 to [`MAX_BENCH_SAMPLES`].
    bench_samples: usize = 1, MAX_BENCH_SAMPLES, "samples";
    /// `stress --budget`: 1,000 to [`MAX_EPISODES`].
    stress_budget: u64 = 1000, MAX_EPISODES, "episodes";
}

/// A finite number in [lo, hi] (`lo_open`: excluding lo); NaN and ±inf are refused.
fn real(s: &str, lo: f64, lo_open: bool, hi: f64, what: &str) -> Result<f64, String> {
    let bracket = if lo_open { '(' } else { '[' };
    let expected = || format!("expected {what}: a finite number in {bracket}{lo}, {hi}]");
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("{}, got {s:?}", expected()))?;
    let above = if lo_open { v > lo } else { v >= lo };
    if !(v.is_finite() && above && v <= hi) {
        return Err(format!("{}, got {v}", expected()));
    }
    Ok(v)
}

/// `--stress-share`: a probability in [0, 1].
pub fn probability(s: &str) -> Result<f64, String> {
    real(s, 0.0, false, 1.0, "a probability")
}

/// `--learning-rate`: (0, 1].
pub fn learning_rate(s: &str) -> Result<f64, String> {
    real(s, 0.0, true, 1.0, "a learning rate")
}

/// `--ent-coef`: [0, 100].
pub fn ent_coef(s: &str) -> Result<f64, String> {
    real(s, 0.0, false, 100.0, "an entropy coefficient")
}

/// `--reward-scale`: (0, 10^6].
pub fn reward_scale(s: &str) -> Result<f64, String> {
    real(s, 0.0, true, 1e6, "a reward scale")
}

/// `--ppm` (pixels per metre): (0, 1000]; the image's size is checked when it is drawn.
pub fn pixels_per_metre(s: &str) -> Result<f64, String> {
    real(s, 0.0, true, 1000.0, "pixels per metre")
}

/// `replay --dt`, seconds: (0, 10].
pub fn replay_dt(s: &str) -> Result<f64, String> {
    real(s, 0.0, true, MAX_REPLAY_DT, "a time step in seconds")
}

/// `replay --min-speed`, m/s: [−[`MAX_REPLAY_SPEED`], [`MAX_REPLAY_SPEED`]].
pub fn replay_min_speed(s: &str) -> Result<f64, String> {
    real(
        s,
        -MAX_REPLAY_SPEED,
        false,
        MAX_REPLAY_SPEED,
        "a speed in m/s",
    )
}

/// `replay --max-speed`, m/s: [0, [`MAX_REPLAY_SPEED`]] or `inf` (no upper clip).
pub fn replay_max_speed(s: &str) -> Result<f64, String> {
    if matches!(s.trim(), "inf" | "+inf" | "infinity" | "Infinity") {
        return Ok(f64::INFINITY);
    }
    real(s, 0.0, false, MAX_REPLAY_SPEED, "a speed in m/s (or inf)")
}

/// Largest `replay --dt`, seconds.
pub const MAX_REPLAY_DT: f64 = 10.0;
/// Largest speed (and speed clip) `replay` takes, m/s.
pub const MAX_REPLAY_SPEED: f64 = 1e4;
/// Largest |x|, |y| of `replay --init`, metres.
pub const MAX_REPLAY_POSITION: f64 = 1e9;
/// Largest |steer| in a control file, radians (or rad/m for the point-mass model).
pub const MAX_REPLAY_STEER: f64 = 10.0;
/// Largest |accel| in a control file, m/s².
pub const MAX_REPLAY_ACCEL: f64 = 1e3;
/// Most ticks (control rows) `replay` simulates.
pub const MAX_REPLAY_TICKS: usize = 10_000_000;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn integers_outside_their_bounds_are_refused_with_the_bound() {
        assert_eq!(episodes("1000"), Ok(1000));
        let e = episodes("18446744073709551615").unwrap_err();
        assert!(e.contains("from 1 to 10000000"), "{e}");
        assert!(episodes("18446744073709551616").is_err());
        assert!(episodes("0").is_err());
        assert!(episodes("-1").is_err());
        assert!(hidden_width("1000000000000").is_err());
        assert_eq!(render_steps("0"), Ok(0));
    }

    #[test]
    fn reals_must_be_finite_and_in_range() {
        assert_eq!(learning_rate("3e-4"), Ok(3e-4));
        for bad in ["0", "-1", "inf", "NaN", "1e308", "x"] {
            assert!(learning_rate(bad).is_err(), "{bad}");
        }
        assert_eq!(replay_max_speed("inf"), Ok(f64::INFINITY));
        assert!(replay_min_speed("inf").is_err());
        assert!(replay_dt("1e308").is_err());
        assert!(
            replay_dt("1e-300").is_ok(),
            "tiny steps are slow, not wrong"
        );
    }
}
