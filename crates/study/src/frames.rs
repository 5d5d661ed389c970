//! Frame strips: what a camera policy saw at the moments that mattered.
//!
//! A strip is one row per moment: the top view, then each camera as an RGB view and (for
//! detection and depth cameras) as the image the network reads, labelled with the time and the
//! mode chosen. [`frame_strip`] picks the moments where H-ReIL switched mode in a recorded
//! episode, re-simulating it from its recorded controls (the episode's own seed gives the same
//! world, and the controls the same ego path, as the serve app's replay does).

use crate::pipeline::StudyError;
use nearmiss_camera::{Frame, Ground, ImageKind, Layers, Renderer};
use nearmiss_figures::{camera_sheet, Panel, SheetRow};
use nearmiss_hreil::evaluation::Recording;
use nearmiss_scenarios::{Env, Scenario, SettingChoice};
use nearmiss_sim::render::{render_pixmap, RenderOptions};
use nearmiss_sim::Control;
use std::path::Path;
use std::sync::Arc;

/// Most rows of a strip.
pub const MAX_MOMENTS: usize = 6;

/// The panels of the current moment of `env`: the top view (labelled `label`), then each of
/// `cameras` (indices into the scenario's cameras).
pub fn moment_panels(
    env: &Env,
    cameras: &[usize],
    opts: &RenderOptions,
    ground: &Ground,
    label: String,
) -> Result<SheetRow, nearmiss_sim::render::RenderError> {
    let scenario = env.scenario();
    let pixmap = render_pixmap(env.world(), opts)?;
    let rgb = pixmap
        .data()
        .chunks_exact(4)
        .flat_map(|p| [p[0], p[1], p[2]])
        .collect();
    let mut row = vec![Panel {
        label,
        width: pixmap.width(),
        height: pixmap.height(),
        rgb,
    }];
    let mut frame = Frame::default();
    for &i in cameras {
        let setup = &scenario.cameras[i];
        let image = &env.observation().images[i];
        if setup.kind != ImageKind::Rgb {
            let mut r = Renderer::new(setup.camera);
            let layers = Layers {
                rgb: true,
                depth: false,
            };
            r.render(env.world(), env.ego(), Some(ground), layers, &mut frame);
            row.push(Panel {
                label: format!("{} (RGB view)", setup.name),
                width: frame.width,
                height: frame.height,
                rgb: std::mem::take(&mut frame.rgb),
            });
        }
        row.push(Panel {
            label: format!("{} ({})", setup.name, setup.kind.as_str()),
            width: image.width,
            height: image.height,
            rgb: image.to_display_rgb(),
        });
    }
    Ok(row)
}

/// The steps (0 = before the first action) to show of a recording: the first, and every step
/// where the mode changed, at most [`MAX_MOMENTS`] in all (evenly thinned when there are more).
pub fn switch_moments(rec: &Recording) -> Vec<usize> {
    let mut steps = vec![0];
    for k in 1..rec.steps.len() {
        if rec.steps[k].mode != rec.steps[k - 1].mode {
            // Step k's action is the first of the new mode: show what it saw (after k steps).
            steps.push(k);
        }
    }
    if steps.len() > MAX_MOMENTS {
        let n = steps.len();
        steps = (0..MAX_MOMENTS)
            .map(|i| steps[i * (n - 1) / (MAX_MOMENTS - 1)])
            .collect();
    }
    steps
}

/// Draws the frame strip of `rec` (an episode of master seed `seed`, settings drawn by
/// `setting`) into `path` (a PNG): one row per [`switch_moments`] moment, labelled with the
/// time and the mode chosen there. Returns the moments drawn.
pub fn frame_strip(
    scenario: &Arc<Scenario>,
    rec: &Recording,
    seed: u64,
    setting: SettingChoice,
    modes: &[String],
    path: &Path,
) -> Result<Vec<usize>, StudyError> {
    let moments = switch_moments(rec);
    let mut env = Env::new(Arc::clone(scenario), setting);
    env.reset_episode(seed, rec.summary.episode);
    let ground = Ground::of(env.world());
    let opts = RenderOptions::default();
    let cameras: Vec<usize> = (0..scenario.cameras.len()).collect();
    let mut rows = Vec::new();
    for (k, step) in rec.steps.iter().enumerate() {
        if moments.contains(&k) {
            let mode = modes.get(step.mode).map_or("?", String::as_str);
            let label = format!("{:.1} s: H-ReIL chooses {mode}", env.world().t);
            let row = moment_panels(&env, &cameras, &opts, &ground, label)
                .map_err(|e| StudyError::Output(format!("{}: {e}", path.display())))?;
            rows.push(row);
        }
        if env.is_done() {
            break;
        }
        env.step(Control::new(step.steer, step.accel))
            .map_err(|e| StudyError::Output(format!("{}: replaying: {e}", path.display())))?;
    }
    camera_sheet(&rows, path)?;
    Ok(moments)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nearmiss_hreil::evaluation::{EpisodeSummaryJson, TrajectoryStep};

    fn rec(modes: &[usize]) -> Recording {
        Recording {
            summary: EpisodeSummaryJson {
                episode: 0,
                setting: "difficult".into(),
                reward: 0.0,
                time: 0.0,
                collision: false,
                destination: false,
            },
            steps: modes
                .iter()
                .map(|&mode| TrajectoryStep {
                    t: 0.0,
                    x: 0.0,
                    y: 0.0,
                    speed: 0.0,
                    progress: 0.0,
                    mode,
                    vehicles: Vec::new(),
                    steer: 0.0,
                    accel: 0.0,
                })
                .collect(),
        }
    }

    #[test]
    fn moments_are_the_start_and_every_switch_at_most_six() {
        assert_eq!(switch_moments(&rec(&[0, 0, 1, 1, 0])), [0, 2, 4]);
        assert_eq!(switch_moments(&rec(&[1, 1, 1])), [0]);
        let many: Vec<usize> = (0..40).map(|k| k % 2).collect();
        let m = switch_moments(&rec(&many));
        assert_eq!(m.len(), MAX_MOMENTS);
        assert_eq!((m[0], m[MAX_MOMENTS - 1]), (0, 39));
    }
}
