//! The paper's metrics over a set of episodes, as one type.
//!
//! [`Metrics`] is what the evaluation computes, what `results.json` stores per method, what the
//! figures draw, what the multi-seed summary reads back and what Python receives. It is plain
//! data and knows nothing of driving: a crate that has episodes describes each one as an
//! [`Outcome`] (through [`Episode`]) and calls [`Metrics::of`].
//!
//! A metric that is not available (no difficult episode, no episode completed) is NaN; JSON has
//! no NaN, so [`nan_as_null`] writes it as `null` and reads `null` back as NaN (serde_json would
//! otherwise write `null` and then refuse to read it).

use serde::{Deserialize, Serialize};

/// What the metrics need of one finished episode.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Outcome {
    /// Sum of the episode's rewards.
    pub reward: f64,
    /// Whether the episode's setting was the difficult one.
    pub difficult: bool,
    /// Whether the ego car collided.
    pub collision: bool,
    /// Whether it reached the destination.
    pub destination: bool,
    /// Simulated time of the episode, seconds.
    pub time: f64,
}

/// A finished episode, as the metrics see it.
pub trait Episode {
    /// Its outcome.
    fn outcome(&self) -> Outcome;
}

impl Episode for Outcome {
    fn outcome(&self) -> Outcome {
        *self
    }
}

/// The paper's metrics over a set of episodes. Field names are `results.json`'s.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// Number of episodes.
    pub episodes: usize,
    /// Mean episode reward. NaN = no episode.
    #[serde(with = "nan_as_null")]
    pub reward_mean: f64,
    /// Half-width of the 95 % confidence interval of the mean reward (1.96 · s / √n).
    #[serde(with = "nan_as_null")]
    pub reward_ci95: f64,
    /// Collisions over difficult-setting episodes, a fraction in [0, 1]. NaN = none difficult.
    #[serde(with = "nan_as_null")]
    pub collision_rate: f64,
    /// Episodes that reached the destination, over all episodes.
    #[serde(with = "nan_as_null")]
    pub success_rate: f64,
    /// Mean simulated time of the episodes that reached the destination, seconds. NaN = none did.
    #[serde(with = "nan_as_null")]
    pub completion_time_mean: f64,
    /// Difficult-setting episodes.
    #[serde(default)]
    pub difficult_episodes: usize,
    /// Collisions over easy-setting episodes (absent from results written before it existed).
    #[serde(with = "nan_as_null", default = "nan")]
    pub easy_collision_rate: f64,
}

fn nan() -> f64 {
    f64::NAN
}

impl Metrics {
    /// Summarises `episodes`.
    pub fn of<E: Episode>(episodes: &[E]) -> Self {
        let outcomes: Vec<Outcome> = episodes.iter().map(Episode::outcome).collect();
        let n = outcomes.len();
        let mean = |xs: &mut dyn Iterator<Item = f64>| {
            let (s, k) = xs.fold((0.0, 0usize), |(s, k), x| (s + x, k + 1));
            if k == 0 {
                f64::NAN
            } else {
                s / k as f64
            }
        };
        let reward_mean = mean(&mut outcomes.iter().map(|e| e.reward));
        let var = if n > 1 {
            outcomes
                .iter()
                .map(|e| (e.reward - reward_mean).powi(2))
                .sum::<f64>()
                / (n - 1) as f64
        } else {
            0.0
        };
        let rate = |difficult: bool| {
            mean(
                &mut outcomes
                    .iter()
                    .filter(|e| e.difficult == difficult)
                    .map(|e| e.collision as u8 as f64),
            )
        };
        Self {
            episodes: n,
            reward_mean,
            reward_ci95: 1.96 * (var / n.max(1) as f64).sqrt(),
            collision_rate: rate(true),
            success_rate: mean(&mut outcomes.iter().map(|e| e.destination as u8 as f64)),
            completion_time_mean: mean(
                &mut outcomes.iter().filter(|e| e.destination).map(|e| e.time),
            ),
            difficult_episodes: outcomes.iter().filter(|e| e.difficult).count(),
            easy_collision_rate: rate(false),
        }
    }

    /// All metrics NaN (for a method that has no episodes), `episodes` 0.
    pub fn unavailable() -> Self {
        Self {
            reward_ci95: f64::NAN,
            ..Self::of::<Outcome>(&[])
        }
    }
}

/// Serde helpers for an `f64` whose NaN (or infinity) means "not available": written as `null`,
/// read from `null` as NaN. Use with `#[serde(with = "nearmiss_metrics::nan_as_null")]`.
pub mod nan_as_null {
    use serde::{Deserialize, Deserializer, Serializer};

    /// Writes a finite value as a number, anything else as `null`.
    pub fn serialize<S: Serializer>(value: &f64, serializer: S) -> Result<S::Ok, S::Error> {
        if value.is_finite() {
            serializer.serialize_some(value)
        } else {
            serializer.serialize_none()
        }
    }

    /// Reads a number, or `null` as NaN.
    pub fn deserialize<'de, D: Deserializer<'de>>(deserializer: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(deserializer)?.unwrap_or(f64::NAN))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ep(reward: f64, difficult: bool, collision: bool, time: Option<f64>) -> Outcome {
        Outcome {
            reward,
            difficult,
            collision,
            destination: time.is_some(),
            time: time.unwrap_or(3.0),
        }
    }

    #[test]
    fn metrics_of_constructed_episodes() {
        let m = Metrics::of(&[
            ep(-1.0, true, true, None),
            ep(-3.0, true, false, Some(10.0)),
            ep(-2.0, false, false, Some(20.0)),
            ep(-2.0, false, true, None),
        ]);
        assert_eq!(m.episodes, 4);
        assert_eq!(m.reward_mean, -2.0);
        // s² = (1 + 1 + 0 + 0) / 3; half-width 1.96 · s / 2.
        assert!((m.reward_ci95 - 1.96 * (2.0f64 / 3.0).sqrt() / 2.0).abs() < 1e-12);
        assert_eq!(m.collision_rate, 0.5);
        assert_eq!(m.easy_collision_rate, 0.5);
        assert_eq!(m.success_rate, 0.5);
        assert_eq!(m.completion_time_mean, 15.0);
        assert_eq!(m.difficult_episodes, 2);
    }

    #[test]
    fn what_is_not_available_is_nan() {
        let m = Metrics::of(&[ep(-1.0, false, false, None)]);
        assert!(m.collision_rate.is_nan(), "no difficult episode");
        assert!(m.completion_time_mean.is_nan(), "none completed");
        assert_eq!(m.reward_ci95, 0.0, "one episode: no spread");
        let none = Metrics::unavailable();
        assert_eq!(none.episodes, 0);
        assert!(none.reward_mean.is_nan() && none.reward_ci95.is_nan());
    }

    #[test]
    fn nan_round_trips_through_json_as_null() {
        let m = Metrics::of(&[ep(-1.0, false, false, None)]);
        let json = serde_json::to_string(&m).expect("serialise");
        assert!(json.contains("\"collision_rate\":null"), "{json}");
        assert!(json.contains("\"completion_time_mean\":null"), "{json}");
        let back: Metrics = serde_json::from_str(&json).expect("deserialise");
        assert_eq!(back.reward_mean, -1.0);
        assert!(back.collision_rate.is_nan());
        assert_eq!(back.episodes, 1);
    }

    #[test]
    fn reads_results_written_before_the_easy_rate_existed() {
        let json = r#"{"episodes": 10, "reward_mean": -2.5, "reward_ci95": 0.1,
            "collision_rate": 0.2, "success_rate": 0.8, "completion_time_mean": null,
            "difficult_episodes": 5, "mode_share": [0.5, 0.5]}"#;
        let m: Metrics = serde_json::from_str(json).expect("older results.json line");
        assert!(m.easy_collision_rate.is_nan());
        assert!(m.completion_time_mean.is_nan());
        assert_eq!(m.difficult_episodes, 5);
    }
}
