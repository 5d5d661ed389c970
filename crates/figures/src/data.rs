//! The plain data the figures are drawn from.
//!
//! These structs know nothing of driving code: the evaluation (crates/hreil) fills them and may
//! store them as JSON beside the figures. Every `f64` field documented as "NaN = not available"
//! serialises a NaN (or an infinity) as `null` and reads `null` back as NaN, so a JSON round trip
//! keeps "not available" (serde_json would otherwise write `null` and then refuse to read it).

use nearmiss_metrics::nan_as_null;
pub use nearmiss_metrics::Metrics;
use serde::{Deserialize, Serialize};

/// One method's metrics in one scenario: one group of bars in [`method_bars`](crate::method_bars).
///
/// The metrics are the workspace's one [`Metrics`] type (collision rate a **fraction in [0, 1]**,
/// drawn as a percentage; completion time in **seconds**; NaN = not available, drawn as no bar);
/// in JSON its fields sit beside `name`, as in `results.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MethodStats {
    /// Method name, e.g. `hreil`, `il`, `aggressive`, `timid`, `random` (these five get fixed
    /// colours and display names; any other name is shown as given, with a palette colour).
    pub name: String,
    /// Its metrics over the evaluation episodes.
    #[serde(flatten)]
    pub metrics: Metrics,
}

impl MethodStats {
    /// A method with just what its bars draw (the other metrics not available): mean reward
    /// and its 95 % half-width, collision rate (fraction), completion time (s), success rate
    /// (fraction), episodes.
    pub fn drawn(
        name: &str,
        reward: (f64, f64),
        collision_rate: f64,
        completion_time_mean: f64,
        success_rate: f64,
        episodes: usize,
    ) -> Self {
        let mut metrics = Metrics::unavailable();
        (metrics.reward_mean, metrics.reward_ci95) = reward;
        metrics.collision_rate = collision_rate;
        metrics.completion_time_mean = completion_time_mean;
        metrics.success_rate = success_rate;
        metrics.episodes = episodes;
        Self {
            name: name.into(),
            metrics,
        }
    }
}

/// `mode` value of a [`ProfilePoint`] that was driven by no mode at all (e.g. plain IL, which
/// has no branches): such points are drawn in the run's method colour.
pub const NO_MODE: usize = usize::MAX;

/// One low-level time step of the ego car in a [`SpeedRun`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ProfilePoint {
    /// Position of the ego car along its nominal direction of travel, in metres.
    #[serde(with = "nan_as_null")]
    pub position: f64,
    /// Speed of the ego car, in metres per second.
    #[serde(with = "nan_as_null")]
    pub speed: f64,
    /// Index of the mode selected at this step, into the figure's `mode_names`
    /// ([`NO_MODE`] when no mode applies).
    pub mode: usize,
}

/// One episode's speed profile for [`speed_profile`](crate::speed_profile).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpeedRun {
    /// Method that drove this episode (one panel per distinct method, in order of appearance).
    pub method: String,
    /// The ego car's states in time order.
    pub points: Vec<ProfilePoint>,
    /// Whether the episode ended in a collision (marked by a black cross at the last point).
    pub collision: bool,
}

/// An oriented rectangle (a building or another static obstacle) in world coordinates.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Rect {
    /// Centre `(x, y)`, in metres.
    pub centre: (f64, f64),
    /// `(length, width)` in metres: length along `heading`, width across it.
    pub size: (f64, f64),
    /// Heading of the length axis, in radians counter-clockwise from +x.
    pub heading: f64,
}

/// One episode laid out in the plane for [`trajectory`](crate::trajectory).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryScene {
    /// Buildings and other static obstacles, drawn grey.
    pub obstacles: Vec<Rect>,
    /// The ego car's position at each time step, `(x, y, mode)`: metres, metres, index into
    /// `mode_names` ([`NO_MODE`] for none).
    pub ego: Vec<(f64, f64, usize)>,
    /// Each ado car's position `(x, y)` in metres at each time step (one inner vector per car).
    pub ados: Vec<Vec<(f64, f64)>>,
    /// Names of the modes, indexed by the ego's mode value (e.g. `["aggressive", "timid"]`).
    pub mode_names: Vec<String>,
    /// Shown x range `(min, max)`, in metres; an empty or non-finite range means "fit the data".
    /// The shown range may grow on one axis to keep the aspect ratio equal.
    pub x_range: (f64, f64),
    /// Shown y range `(min, max)`, in metres (same rules as `x_range`).
    pub y_range: (f64, f64),
}

/// One method's completion times for [`completion_curve`](crate::completion_curve).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CompletionSeries {
    /// Method name (colours and display names as in [`MethodStats::name`]).
    pub method: String,
    /// One entry per run: the time in seconds at which the ego reached the destination, or
    /// `None` if it never did (collision or time-out). Non-finite or negative times count as
    /// never completed.
    pub completion_times: Vec<Option<f64>>,
}

/// One learning curve for [`learning_curve`](crate::learning_curve).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LearningSeries {
    /// Legend label (a method name such as `hreil` gets that method's colour).
    pub label: String,
    /// `(global_step, episodic_return)` pairs: environment steps so far and the return of an
    /// episode that ended then. Any order; non-finite pairs are skipped.
    pub points: Vec<(f64, f64)>,
}

/// The frame of [`rating_bars`](crate::rating_bars): title, axis and scale.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RatingChart {
    /// The figure's title.
    pub title: String,
    /// The y axis description, e.g. "rating (mean ± 95 % CI)".
    pub y_desc: String,
    /// The rating scale `(lowest, highest)`, e.g. `(1.0, 7.0)`: the y axis spans it and bars
    /// rise from its lowest rating.
    pub scale: (f64, f64),
    /// A muted line under the title (e.g. which test the annotations report), if any.
    pub note: Option<String>,
}

/// One method's bar in [`rating_bars`](crate::rating_bars).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RatingBar {
    /// Method name (colours and display names as in [`MethodStats::name`]).
    pub name: String,
    /// Mean rating, on the chart's scale. NaN = not available.
    #[serde(with = "nan_as_null")]
    pub mean: f64,
    /// 95 % interval of the mean `(low, high)`, on the same scale; `None` = no whisker.
    pub ci95: Option<(f64, f64)>,
    /// Number of ratings behind the mean.
    pub n: usize,
    /// Text above the bar, e.g. "** p = 0.0012" for a test against the reference method.
    pub annotation: Option<String>,
}

/// Serde helper: NaN and infinities are written as `null`; `null` reads back as NaN.
#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn method_stats_flatten_the_metrics_beside_the_name() {
        let mut metrics = Metrics::unavailable();
        metrics.reward_mean = -3.5;
        metrics.episodes = 100;
        let stats = MethodStats {
            name: "timid".into(),
            metrics,
        };
        let json = serde_json::to_string(&stats).expect("serialise");
        assert!(json.contains("\"name\":\"timid\""), "{json}");
        assert!(json.contains("\"reward_ci95\":null"), "{json}");
        let back: MethodStats = serde_json::from_str(&json).expect("deserialise");
        assert_eq!(back.metrics.reward_mean, -3.5);
        assert!(back.metrics.reward_ci95.is_nan());
        assert_eq!(back.metrics.episodes, 100);
    }

    #[test]
    fn other_types_round_trip() {
        let run = SpeedRun {
            method: "hreil".into(),
            points: vec![ProfilePoint {
                position: 1.0,
                speed: 2.0,
                mode: NO_MODE,
            }],
            collision: true,
        };
        let back: SpeedRun =
            serde_json::from_str(&serde_json::to_string(&run).expect("ser")).expect("de");
        assert_eq!(back, run);
        let series = CompletionSeries {
            method: "il".into(),
            completion_times: vec![Some(3.0), None],
        };
        let back: CompletionSeries =
            serde_json::from_str(&serde_json::to_string(&series).expect("ser")).expect("de");
        assert_eq!(back, series);
    }
}
