//! The study's figures of one scenario, drawn from its evaluation.

use crate::config::{StudyConfig, METHODS};
use crate::pipeline::{io, StudyError};
use nearmiss_figures as fig;
use nearmiss_hreil::evaluation::{self, is_difficult, EvalConfig, MethodResult, Models, Recording};
use nearmiss_hreil::high_level_policy::run_paths;
use nearmiss_scenarios::seeds::Purpose;
use nearmiss_scenarios::{Env, Scenario, SettingChoice};
use nearmiss_sim::{Body, EntityKind};
use std::path::Path;
use std::sync::Arc;

fn stats(r: &MethodResult) -> fig::MethodStats {
    fig::MethodStats {
        name: r.name.clone(),
        metrics: r.metrics,
    }
}

/// The H-ReIL episode the figures show: its first difficult recording, else its first.
fn shown_hreil_episode(results: &[MethodResult]) -> Option<&Recording> {
    let h = results.iter().find(|r| r.name == "hreil")?;
    h.recordings
        .iter()
        .find(|r| is_difficult(r))
        .or(h.recordings.first())
}

fn mode_of(method: &str, mode: usize) -> usize {
    if method == "il" {
        fig::NO_MODE
    } else {
        mode
    }
}

/// Draws `scenario`'s figures into `run_dir/figures` from its evaluation `results` (and,
/// for Cross Traffic, a completion-rate evaluation of its own); returns (title, PNG path
/// relative to the study's directory) per figure.
pub fn draw_figures(
    s: &Arc<Scenario>,
    run_dir: &Path,
    config: &StudyConfig,
    results: &[MethodResult],
    modes: &[String],
) -> Result<Vec<(String, String)>, StudyError> {
    let (coil, il, hreil) = run_paths(run_dir);
    let name = s.name().to_string();
    let dir = run_dir.join("figures");
    std::fs::create_dir_all(&dir).map_err(io(&dir))?;
    let mut made = Vec::new();
    let rel = |stem: &str| format!("{name}/figures/{stem}.png");
    // Bars of every metric.
    let all: Vec<fig::MethodStats> = results.iter().map(stats).collect();
    fig::method_bars(&name, &all, &dir.join("metrics"))?;
    made.push((
        "Reward, collision rate and completion time".into(),
        rel("metrics"),
    ));
    // Speed against position (the paper shows Halting Car and Wrong Direction).
    if name == "halting-car" || name == "wrong-direction" {
        let runs: Vec<fig::SpeedRun> = results
            .iter()
            .filter(|r| r.name != "random")
            .flat_map(|r| {
                r.recordings
                    .iter()
                    .filter(|rec| is_difficult(rec))
                    .take(10)
                    .map(move |rec| speed_run(&r.name, rec))
            })
            .collect();
        fig::speed_profile(
            &format!("{name}: ego speed along the route (difficult episodes)"),
            &runs,
            modes,
            &dir.join("speed"),
        )?;
        made.push(("Speed against position".into(), rel("speed")));
    }
    // One difficult H-ReIL episode in the plane.
    if let Some(rec) = shown_hreil_episode(results) {
        let scene = trajectory_scene(s, rec, modes);
        fig::trajectory(
            &format!(
                "{name}: H-ReIL, episode {} ({})",
                rec.summary.episode,
                if rec.summary.collision {
                    "collision"
                } else if rec.summary.destination {
                    "arrived"
                } else {
                    "timed out"
                }
            ),
            &scene,
            &dir.join("trajectory"),
        )?;
        made.push(("Trajectory coloured by mode".into(), rel("trajectory")));
    }
    // Completion rate against the time limit (the paper: Cross Traffic, 500 runs).
    if name == "cross-traffic" {
        let models = Models::load(s, Some(&coil), Some(&il), Some(&hreil))?;
        let names: Vec<String> = METHODS.iter().map(|m| m.to_string()).collect();
        let methods = evaluation::methods(s, &models, &names)?;
        let cfg = EvalConfig {
            decision: None,
            episodes: config.completion_runs,
            seed: config.seed_of(Purpose::Completion, s.name(), 0),
            setting: SettingChoice::Mixed,
            decision_steps: None,
            record: 0,
        };
        let res = evaluation::evaluate(s, &models, &methods, &cfg)?;
        let series: Vec<fig::CompletionSeries> = res
            .iter()
            .map(|r| fig::CompletionSeries {
                method: r.name.clone(),
                completion_times: r
                    .episodes
                    .iter()
                    .map(|e| e.destination.then_some(e.time))
                    .collect(),
            })
            .collect();
        fig::completion_curve(
            &format!(
                "{name}: completion rate against the time limit ({} runs)",
                config.completion_runs
            ),
            &series,
            &dir.join("completion"),
        )?;
        made.push((
            "Completion rate against the time limit".into(),
            rel("completion"),
        ));
    }
    // A camera scenario: what the cameras saw where H-ReIL switched mode (a difficult episode).
    if !s.cameras.is_empty() {
        if let Some(rec) = shown_hreil_episode(results) {
            let seed = config.eval_seed(s.name());
            let path = dir.join("frames.png");
            crate::frames::frame_strip(s, rec, seed, SettingChoice::Mixed, modes, &path)?;
            made.push((
                format!(
                    "What the cameras saw where H-ReIL switched (episode {})",
                    rec.summary.episode
                ),
                format!("{name}/figures/frames.png"),
            ));
        }
    }
    // PPO's learning curve.
    let csv_path = hreil.join("training.csv");
    let csv = std::fs::read_to_string(&csv_path).map_err(io(&csv_path))?;
    let points: Vec<(f64, f64)> = csv
        .lines()
        .skip(1)
        .filter_map(|l| {
            let mut f = l.split(',');
            let _update = f.next()?;
            let step: f64 = f.next()?.parse().ok()?;
            let ret: f64 = f.next()?.parse().ok()?;
            Some((step, ret))
        })
        .collect();
    fig::learning_curve(
        &format!("{name}: H-ReIL training (PPO)"),
        &[fig::LearningSeries {
            label: "hreil".into(),
            points,
        }],
        &dir.join("learning"),
    )?;
    made.push(("PPO learning curve".into(), rel("learning")));
    Ok(made)
}

fn speed_run(method: &str, rec: &Recording) -> fig::SpeedRun {
    fig::SpeedRun {
        method: method.into(),
        points: rec
            .steps
            .iter()
            .map(|p| fig::ProfilePoint {
                position: p.progress,
                speed: p.speed,
                mode: mode_of(method, p.mode),
            })
            .collect(),
        collision: rec.summary.collision,
    }
}

fn trajectory_scene(s: &Arc<Scenario>, rec: &Recording, modes: &[String]) -> fig::TrajectoryScene {
    let mut env = Env::new(Arc::clone(s), SettingChoice::Mixed);
    env.reset_episode(0, rec.summary.episode);
    let obstacles = env
        .world()
        .entities()
        .iter()
        .filter(|e| e.kind == EntityKind::RectangleBuilding)
        .filter_map(|e| match e.body {
            Body::Rectangle { size } => Some(fig::Rect {
                centre: (e.center().x, e.center().y),
                size: (size.x, size.y),
                heading: e.heading(),
            }),
            _ => None,
        })
        .collect();
    let cars = rec.steps.first().map_or(0, |p| p.vehicles.len());
    let ados = (0..cars)
        .map(|k| {
            rec.steps
                .iter()
                .filter_map(|p| p.vehicles.get(k).copied())
                .collect()
        })
        .collect();
    let w = &s.spec.world;
    fig::TrajectoryScene {
        obstacles,
        ego: rec.steps.iter().map(|p| (p.x, p.y, p.mode)).collect(),
        ados,
        mode_names: modes.to_vec(),
        x_range: (0.0, w.width.get()),
        y_range: (0.0, w.height.get()),
    }
}
