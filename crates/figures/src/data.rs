//! The plain data the figures are drawn from.
//!
//! These structs know nothing of driving code: the evaluation (crates/hreil) fills them and may
//! store them as JSON beside the figures. Every `f64` field documented as "NaN = not available"
//! serialises a NaN (or an infinity) as `null` and reads `null` back as NaN, so a JSON round trip
//! keeps "not available" (serde_json would otherwise write `null` and then refuse to read it).

use serde::{Deserialize, Serialize};

/// One method's metrics in one scenario: one group of bars in [`method_bars`](crate::method_bars).
///
/// The field names match `results.json` (`reward_mean`, `reward_ci95`, …).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MethodStats {
    /// Method name, e.g. `hreil`, `il`, `aggressive`, `timid`, `random` (these five get fixed
    /// colours and display names; any other name is shown as given, with a palette colour).
    pub name: String,
    /// Average episode reward (reward units, as summed by the environment). NaN = not available.
    #[serde(with = "nan_as_null")]
    pub reward_mean: f64,
    /// Half-width of the 95 % confidence interval of `reward_mean` (same units): the error bar
    /// spans `reward_mean ± reward_ci95`. NaN = no error bar.
    #[serde(with = "nan_as_null")]
    pub reward_ci95: f64,
    /// Collision rate over the difficult-setting episodes, as a **fraction in [0, 1]**
    /// (drawn as a percentage). NaN = not available (e.g. no difficult episode).
    #[serde(with = "nan_as_null")]
    pub collision_rate: f64,
    /// Mean completion time over the episodes that reached the destination, in **seconds**.
    /// NaN = not available (no episode completed).
    #[serde(with = "nan_as_null")]
    pub completion_time_mean: f64,
    /// Fraction of episodes that reached the destination, in [0, 1] (shown under the method's
    /// name). NaN = not available.
    #[serde(with = "nan_as_null")]
    pub success_rate: f64,
    /// Number of evaluation episodes behind these numbers.
    pub episodes: usize,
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
mod nan_as_null {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(value: &f64, serializer: S) -> Result<S::Ok, S::Error> {
        if value.is_finite() {
            serializer.serialize_some(value)
        } else {
            serializer.serialize_none()
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(deserializer: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(deserializer)?.unwrap_or(f64::NAN))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nan_round_trips_through_json_as_null() {
        let stats = MethodStats {
            name: "timid".into(),
            reward_mean: -3.5,
            reward_ci95: f64::NAN,
            collision_rate: 0.0,
            completion_time_mean: f64::INFINITY,
            success_rate: 1.0,
            episodes: 100,
        };
        let json = serde_json::to_string(&stats).expect("serialise");
        assert!(json.contains("\"reward_ci95\":null"), "{json}");
        assert!(json.contains("\"completion_time_mean\":null"), "{json}");
        let back: MethodStats = serde_json::from_str(&json).expect("deserialise");
        assert_eq!(back.reward_mean, -3.5);
        assert!(back.reward_ci95.is_nan());
        assert!(back.completion_time_mean.is_nan());
        assert_eq!(back.episodes, 100);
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
