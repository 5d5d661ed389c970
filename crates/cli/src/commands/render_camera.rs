//! `nearmiss render --camera`: the top view beside what the ego's cameras see.
//!
//! Each camera shows as an RGB picture of its view and, for detection and depth cameras, also
//! as the image the policy observes. Without `--scenario`, one row per built-in camera variant,
//! each in a difficult episode of its last mode (timid in the built-ins) at the first step where the watched car
//! covers at least 1 % of the cameras' pixels (else where it covers most): the figure in
//! docs/camera.md.

use anyhow::Result;
use nearmiss_camera::Ground;
use nearmiss_figures::SheetRow;
use nearmiss_scenarios::rng::{episode_rng, Process};
use nearmiss_scenarios::{Env, Policy, Scenario};
use nearmiss_sim::render::RenderOptions;
use nearmiss_sim::EntityId;
use nearmiss_study::frames::moment_panels;
use std::sync::Arc;

/// Which cameras to show: one by name, or `all`.
pub fn chosen(scenario: &Scenario, camera: &str) -> Result<Vec<usize>> {
    if scenario.cameras.is_empty() {
        crate::user_bail!(
            "scenario {:?} has no cameras; its camera variant is {}-camera (see `nearmiss scenarios`)",
            scenario.name(),
            scenario.name()
        );
    }
    if camera == "all" {
        return Ok((0..scenario.cameras.len()).collect());
    }
    match scenario.cameras.iter().position(|c| c.name == camera) {
        Some(i) => Ok(vec![i]),
        None => crate::user_bail!(
            "scenario {:?} has no camera {camera:?}; its cameras: {} (or `all`)",
            scenario.name(),
            scenario
                .cameras
                .iter()
                .map(|c| c.name.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

/// The panels of one moment of `env`: the top view, then each chosen camera.
pub fn panels(
    env: &Env,
    cameras: &[usize],
    opts: &RenderOptions,
    ground: &Ground,
) -> Result<SheetRow> {
    let label = format!("{}, {:.1} s", env.scenario().name(), env.world().t);
    Ok(moment_panels(env, cameras, opts, ground, label)?)
}

/// The row of the docs figure for `scenario`: a difficult episode of its last mode, at the
/// first step where the watched car covers at least 1 % of the cameras' pixels, or else where
/// it covers the most.
pub fn best_view(scenario: &Arc<Scenario>, seed: u64, opts: &RenderOptions) -> Result<SheetRow> {
    let watched = EntityId(scenario.spec.statics.len() + 1 + scenario.watch_index());
    let total: usize = scenario.cameras.iter().map(|c| c.camera.pixels()).sum();
    let play = |until: Option<usize>| -> Result<(Env, usize)> {
        let mut env = Env::new(
            Arc::clone(scenario),
            nearmiss_scenarios::SettingChoice::Difficult,
        );
        env.reset_episode(seed, 0);
        let mut policy = scenario.expert(scenario.mode_count() - 1);
        let mut rng = episode_rng(seed, scenario.episodes_of(), 0, Process::Policy);
        policy.reset(&mut rng);
        let (mut best, mut best_px, mut step) = (0, 0, 0);
        loop {
            let px: usize = (0..scenario.cameras.len())
                .filter_map(|i| env.camera_frame(i))
                .map(|f| f.pixels_of(watched))
                .sum();
            if px > best_px && best_px * 100 < total {
                (best, best_px) = (step, px);
            }
            if until == Some(step) || env.is_done() {
                return Ok((env, best));
            }
            let out = env.step(policy.act(env.observation(), &mut rng))?;
            step += 1;
            if out.info.collision {
                return Ok((env, best));
            }
        }
    };
    let (_, best) = play(None)?;
    let (env, _) = play(Some(best))?;
    let ground = Ground::of(env.world());
    let cameras: Vec<usize> = (0..scenario.cameras.len()).collect();
    panels(&env, &cameras, opts, &ground)
}
