//! Learned modes against their experts: in closed loop on the evaluation episodes, each
//! learned mode should collide within [`COLLISION_BOUND`] of its expert's rate (difficult
//! episodes) and complete within [`TIME_BOUND`] of its expert's time.

use nearmiss_hreil::evaluation::MethodResult;
use nearmiss_metrics::nan_as_null;
use serde::{Deserialize, Serialize};

/// The largest allowed |learned − expert| collision rate (difficult episodes), as a fraction.
pub const COLLISION_BOUND: f64 = 0.05;
/// The largest allowed |learned / expert − 1| completion time.
pub const TIME_BOUND: f64 = 0.10;

/// One mode's comparison.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModeCheck {
    /// Mode name.
    pub mode: String,
    /// The expert's collision rate over difficult episodes.
    #[serde(deserialize_with = "nan_as_null::deserialize")]
    pub expert_collision_rate: f64,
    /// The learned mode's.
    #[serde(deserialize_with = "nan_as_null::deserialize")]
    pub learned_collision_rate: f64,
    /// The expert's mean completion time, seconds.
    #[serde(deserialize_with = "nan_as_null::deserialize")]
    pub expert_completion_time: f64,
    /// The learned mode's.
    #[serde(deserialize_with = "nan_as_null::deserialize")]
    pub learned_completion_time: f64,
    /// The expert's success rate.
    #[serde(deserialize_with = "nan_as_null::deserialize")]
    pub expert_success_rate: f64,
    /// The learned mode's.
    #[serde(deserialize_with = "nan_as_null::deserialize")]
    pub learned_success_rate: f64,
    /// learned − expert collision rate, percentage points.
    #[serde(deserialize_with = "nan_as_null::deserialize")]
    pub collision_delta_pp: f64,
    /// (learned / expert − 1) completion time, per cent.
    #[serde(deserialize_with = "nan_as_null::deserialize")]
    pub time_delta_pct: f64,
    /// Both within their bounds (false if a number is missing).
    pub within_bounds: bool,
}

/// Compares every mode in `modes` that both `learned` and `experts` evaluated (by name); a
/// mode missing from either is skipped.
pub fn check_modes(
    modes: &[String],
    learned: &[MethodResult],
    experts: &[MethodResult],
) -> Vec<ModeCheck> {
    modes
        .iter()
        .filter_map(|m| {
            let l = &learned.iter().find(|r| &r.name == m)?.metrics;
            let e = &experts.iter().find(|r| &r.name == m)?.metrics;
            let dc = l.collision_rate - e.collision_rate;
            let dt = l.completion_time_mean / e.completion_time_mean - 1.0;
            Some(ModeCheck {
                mode: m.clone(),
                expert_collision_rate: e.collision_rate,
                learned_collision_rate: l.collision_rate,
                expert_completion_time: e.completion_time_mean,
                learned_completion_time: l.completion_time_mean,
                expert_success_rate: e.success_rate,
                learned_success_rate: l.success_rate,
                collision_delta_pp: 100.0 * dc,
                time_delta_pct: 100.0 * dt,
                // NaN (no difficult or no completed episodes) fails both comparisons.
                within_bounds: dc.abs() <= COLLISION_BOUND && dt.abs() <= TIME_BOUND,
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use nearmiss_scenarios::{EpisodeSummary, Metrics, Setting};

    fn result(name: &str, collisions: usize, time: f64) -> MethodResult {
        let episodes: Vec<EpisodeSummary> = (0..100)
            .map(|k| EpisodeSummary {
                episode: k,
                setting: Setting::Difficult,
                reward: -time,
                steps: 10,
                time,
                collision: (k as usize) < collisions,
                destination: (k as usize) >= collisions,
                off_map: false,
                truncated: false,
            })
            .collect();
        MethodResult {
            name: name.into(),
            metrics: Metrics::of(&episodes),
            episodes,
            mode_share: vec![],
            recordings: vec![],
        }
    }

    #[test]
    fn bounds_are_five_points_and_ten_per_cent() {
        let modes = vec!["a".to_string(), "t".to_string(), "gone".to_string()];
        let experts = [result("a", 40, 10.0), result("t", 0, 20.0)];
        let ok = [result("a", 45, 10.9), result("t", 5, 18.1)];
        let checks = check_modes(&modes, &ok, &experts);
        assert_eq!(checks.len(), 2);
        assert!(checks.iter().all(|c| c.within_bounds), "{checks:?}");
        assert!((checks[0].collision_delta_pp - 5.0).abs() < 1e-9);
        let bad = [result("a", 46, 10.0), result("t", 0, 22.5)];
        let checks = check_modes(&modes, &bad, &experts);
        assert!(checks.iter().all(|c| !c.within_bounds), "{checks:?}");
        // No completed episode: not within.
        let never = [result("t", 100, 20.0)];
        assert!(!check_modes(&modes, &never, &experts)[0].within_bounds);
    }
}
