//! The low-level environment P_l: one scenario episode at a time.
//!
//! `reset(seed)` samples the setting and the initial positions; `step(action)` applies the
//! ego's (steering, acceleration), lets every other vehicle act, ticks the world and reports
//! the observation, reward, termination (collision, destination, leaving the map),
//! truncation (horizon) and info.

use crate::ado::AdoController;
use crate::observation::{Observation, VehicleObs};
use crate::rng::{noise, uniform, EpisodeKey, Process, StepStream};
use crate::scenario::Scenario;
use crate::spec::{AdoPolicySpec, EasyRole, Interval, StaticSpec, VehicleKind};
use nearmiss_camera::detector::draw;
use nearmiss_camera::{DetectionBox, Frame, Image, ImageKind, Layers, Renderer};
use nearmiss_sim::geometry::Point;
use nearmiss_sim::{Color, Control, Entity, EntityId, World};
use rand::{Rng as _, RngExt};
use std::sync::Arc;

/// Difficult (the ado car is careless or aggressive) or easy (no possible collision).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Setting {
    /// The ado car is likely to collide with the ego.
    Difficult,
    /// The ado car is absent or harmless.
    Easy,
}

impl Setting {
    /// `difficult` or `easy`.
    pub fn as_str(self) -> &'static str {
        match self {
            Setting::Difficult => "difficult",
            Setting::Easy => "easy",
        }
    }
}

/// How settings are chosen at reset.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum SettingChoice {
    /// Sampled: difficult with the scenario's probability (½ by default).
    #[default]
    Mixed,
    /// Always difficult.
    Difficult,
    /// Always easy.
    Easy,
}

/// The ego's true state.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct EgoState {
    /// x, metres.
    pub x: f64,
    /// y, metres.
    pub y: f64,
    /// Heading, radians.
    pub heading: f64,
    /// Speed, m/s.
    pub speed: f64,
}

/// What happened in a step, beyond the observation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepInfo {
    /// The ego collided with something.
    pub collision: bool,
    /// The ego reached its destination.
    pub destination: bool,
    /// The ego left the map.
    pub off_map: bool,
    /// Simulated time after the step, seconds.
    pub t: f64,
    /// This episode's setting.
    pub setting: Setting,
    /// The ego's true state after the step.
    pub ego: EgoState,
    /// Whether the watched (ado) car was visible to the ego.
    pub ado_visible: bool,
    /// The action as applied (clipped to the bounds); zero after reset.
    pub applied: Control,
}

/// The result of a step (the observation is read with [`Env::observation`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepOutcome {
    /// Reward of this step.
    pub reward: f64,
    /// The episode ended (collision, destination, off the map).
    pub terminated: bool,
    /// The episode hit the horizon.
    pub truncated: bool,
    /// Details.
    pub info: StepInfo,
}

/// Errors of [`Env::step`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EnvError {
    /// The action had a NaN component.
    #[error("the action ({steering}, {acceleration}) has a NaN component")]
    NanAction {
        /// Steering given.
        steering: f64,
        /// Acceleration given.
        acceleration: f64,
    },
    /// `step` before `reset`, or after the episode ended.
    #[error("step called on a finished episode; call reset first")]
    EpisodeOver,
    /// The simulator refused a control (an ado policy computed a non-finite one).
    #[error(transparent)]
    Sim(#[from] nearmiss_sim::SimError),
}

impl EnvError {
    /// Whether the caller caused it: a NaN action or a step on a finished episode is the
    /// caller's mistake; a non-finite ado control comes from the scenario's numbers, which
    /// the user wrote.
    pub fn is_user_error(&self) -> bool {
        match self {
            EnvError::NanAction { .. } | EnvError::EpisodeOver => true,
            EnvError::Sim(e) => e.is_user_error(),
        }
    }
}

/// A camera's renderer, its last frame and its detector's per-step draws.
struct CameraRig {
    renderer: Renderer,
    frame: Frame,
    boxes: Vec<DetectionBox>,
    detector_rng: StepStream,
}

struct VehicleSlot {
    id: Option<EntityId>,
    controller: AdoController,
    /// The ado policy's per-step draws.
    policy_rng: StepStream,
    /// The observation noise of this vehicle, per step.
    noise_rng: StepStream,
    /// The entity that last hid it from the ego (tried first at the next step).
    sight_hint: Option<usize>,
}

/// One copy of the low-level environment.
pub struct Env {
    scenario: Arc<Scenario>,
    choice: SettingChoice,
    world: World,
    ego: EntityId,
    vehicles: Vec<VehicleSlot>,
    cameras: Vec<CameraRig>,
    /// This episode's θ (see [`crate::params`]).
    theta: Vec<f64>,
    setting: Setting,
    steps: u32,
    max_steps: u32,
    done: bool,
    obs: Observation,
    /// The observation before the latest step (the one its action was chosen from).
    prev_obs: Observation,
    last_info: StepInfo,
}

impl Env {
    /// An environment for `scenario`; call [`Env::reset`] before stepping.
    pub fn new(scenario: Arc<Scenario>, choice: SettingChoice) -> Self {
        let spec = &scenario.spec;
        let max_steps = (spec.horizon.get() / spec.dt.get()).round().max(1.0) as u32;
        let n = spec.vehicles.len();
        let mut env = Self {
            world: World::new(
                spec.dt.get(),
                spec.world.width.get(),
                spec.world.height.get(),
            ),
            ego: EntityId(0),
            vehicles: {
                let key = EpisodeKey::new(0, "", 0);
                spec.vehicles
                    .iter()
                    .enumerate()
                    .map(|(i, v)| VehicleSlot {
                        id: None,
                        controller: AdoController::new(v.policy.clone(), v.speed.get()),
                        policy_rng: key.step_stream(Process::Ado(i)),
                        noise_rng: key.step_stream(Process::Noise(i)),
                        sight_hint: None,
                    })
                    .collect()
            },
            cameras: scenario
                .cameras
                .iter()
                .enumerate()
                .map(|(i, c)| CameraRig {
                    renderer: Renderer::new(c.camera),
                    frame: Frame::default(),
                    boxes: Vec::new(),
                    detector_rng: EpisodeKey::new(0, "", 0).step_stream(Process::Detector(i)),
                })
                .collect(),
            theta: Vec::new(),
            setting: Setting::Difficult,
            steps: 0,
            max_steps,
            done: true,
            obs: Observation {
                values: Vec::with_capacity(scenario.layout.len()),
                vehicles: vec![None; n],
                images: scenario
                    .cameras
                    .iter()
                    .map(|c| Image::new(c.kind, c.camera.width, c.camera.height))
                    .collect(),
                ..Default::default()
            },
            prev_obs: Observation::default(),
            last_info: StepInfo {
                collision: false,
                destination: false,
                off_map: false,
                t: 0.0,
                setting: Setting::Difficult,
                ego: EgoState::default(),
                ado_visible: false,
                applied: Control::default(),
            },
            scenario,
            choice,
        };
        env.obs.values.resize(env.scenario.layout.len(), 0.0);
        env.prev_obs = env.obs.clone();
        env
    }

    /// The scenario.
    pub fn scenario(&self) -> &Arc<Scenario> {
        &self.scenario
    }

    /// The world (for rendering and inspection).
    pub fn world(&self) -> &World {
        &self.world
    }

    /// The ego's entity id.
    pub fn ego(&self) -> EntityId {
        self.ego
    }

    /// The latest observation.
    pub fn observation(&self) -> &Observation {
        &self.obs
    }

    /// The observation before the latest step: the one its action was chosen from (after
    /// reset, the same as [`Env::observation`]).
    pub fn previous_observation(&self) -> &Observation {
        &self.prev_obs
    }

    /// The latest info (after reset: the initial state).
    pub fn info(&self) -> &StepInfo {
        &self.last_info
    }

    /// This episode's setting.
    pub fn setting(&self) -> Setting {
        self.setting
    }

    /// Whether the episode has ended (or never started).
    pub fn is_done(&self) -> bool {
        self.done
    }

    /// Starts episode `episode` of `master_seed` (its streams keyed by (master seed, scenario,
    /// episode)); returns the first observation.
    pub fn reset_episode(&mut self, master_seed: u64, episode: u64) -> &Observation {
        let key = EpisodeKey::new(master_seed, self.scenario.episodes_of(), episode);
        self.reset(key)
    }

    /// Starts the episode named by `key`: every random process draws from its own stream of
    /// it (see [`crate::rng`]: common random numbers); returns the first observation.
    /// A case scenario's episodes all start from its pinned θ; a scenario with
    /// [`crate::Scenario::situations`] asks them for each episode's θ.
    pub fn reset(&mut self, key: EpisodeKey) -> &Observation {
        let scenario = Arc::clone(&self.scenario);
        let sampled = scenario.situations.as_ref().and_then(|s| s.situation(&key));
        let given = match (&scenario.case, &sampled) {
            (Some(c), _) => Some(c.theta.as_slice()),
            (None, Some(t)) if t.len() == scenario.parameters.len() => Some(t.as_slice()),
            _ => None,
        };
        self.start(key, given);
        &self.obs
    }

    /// Starts the episode named by `key` from the situation θ (one unit draw per
    /// [`crate::params`] parameter, in order) instead of drawing it; everything drawn per step
    /// still comes from `key`'s streams. With the θ that `key` would draw, this is exactly
    /// [`Env::reset`].
    ///
    /// # Errors
    /// θ of the wrong length or with a value outside [0, 1).
    pub fn reset_with(
        &mut self,
        key: EpisodeKey,
        theta: &[f64],
    ) -> Result<&Observation, crate::params::ParamsError> {
        crate::params::check(&self.scenario.parameters, theta)?;
        self.start(key, Some(theta));
        Ok(&self.obs)
    }

    /// The θ of the current episode: the unit draws it made (or was given).
    pub fn parameters(&self) -> &[f64] {
        &self.theta
    }

    fn start(&mut self, key: EpisodeKey, given: Option<&[f64]>) {
        let scenario = Arc::clone(&self.scenario);
        let spec = &scenario.spec;
        self.theta.clear();
        let mut next = 0usize;
        // One unit draw of parameter `next` (in θ's order): given, or from `process`'s stream.
        let mut unit = |rng: &mut crate::rng::Rng, theta: &mut Vec<f64>| -> f64 {
            let u = match given {
                Some(t) => t[next],
                None => rng.random::<f64>(),
            };
            next += 1;
            theta.push(u);
            u
        };
        let p = spec.settings.difficult_probability.get();
        let setting_is_parameter = p > 0.0 && p < 1.0;
        let drawn_setting = if setting_is_parameter {
            unit(&mut key.stream(Process::Setting), &mut self.theta) < p
        } else {
            p >= 1.0
        };
        self.setting = match self.choice {
            SettingChoice::Difficult => Setting::Difficult,
            SettingChoice::Easy => Setting::Easy,
            SettingChoice::Mixed if drawn_setting => Setting::Difficult,
            SettingChoice::Mixed => Setting::Easy,
        };
        // `uniform` of the streams, or of θ: lo + (hi − lo) · u, no draw for a single value.
        let mut interval = |rng: &mut crate::rng::Rng, iv: Interval, theta: &mut Vec<f64>| {
            if iv.hi > iv.lo {
                iv.lo + (iv.hi - iv.lo) * unit(rng, theta)
            } else {
                iv.lo
            }
        };
        let mut world = static_world(spec);
        let e = &spec.ego;
        let heading = e.heading.get();
        let shift = Point::from_angle(heading)
            * interval(
                &mut key.stream(Process::EgoStart),
                e.start_noise,
                &mut self.theta,
            );
        self.ego = world.add(ego_entity(
            e,
            Point::new(e.start[0].get(), e.start[1].get()) + shift,
        ));
        for (i, (slot, v)) in self.vehicles.iter_mut().zip(&spec.vehicles).enumerate() {
            slot.policy_rng = key.step_stream(Process::Ado(i));
            slot.noise_rng = key.step_stream(Process::Noise(i));
            slot.sight_hint = None;
            // θ's coordinates of this vehicle, drawn (or read) whether or not it takes part,
            // so that θ has one layout in both settings.
            let along = interval(
                &mut key.stream(Process::VehicleStart(i)),
                v.start_noise,
                &mut self.theta,
            );
            let mut episode_rng = key.stream(Process::AdoEpisode(i));
            let mut cut_in = Vec::new();
            if let AdoPolicySpec::CutIn {
                turn_y, conflict_y, ..
            } = &v.policy
            {
                for iv in [*turn_y, *conflict_y] {
                    cut_in.push(interval(&mut episode_rng, iv, &mut self.theta));
                }
            }
            let easy = self.setting == Setting::Easy;
            if easy && v.easy == EasyRole::Absent {
                slot.id = None;
                continue;
            }
            let policy = if easy {
                v.easy_policy.as_ref().unwrap_or(&v.policy)
            } else {
                &v.policy
            };
            slot.controller = AdoController::new(policy.clone(), v.speed.get());
            let h = v.heading.get();
            let start =
                Point::new(v.start[0].get(), v.start[1].get()) + Point::from_angle(h) * along;
            let ent = vehicle_entity(v, start);
            // The difficult policy's draws are θ's; an easy policy of its own draws from the
            // episode's stream.
            let mut drawn = cut_in.into_iter();
            let same = std::ptr::eq(policy, &v.policy);
            slot.controller.reset(
                &mut |iv: Interval| match (same, drawn.next()) {
                    (true, Some(x)) => x,
                    _ => uniform(&mut episode_rng, iv),
                },
                v.speed.get(),
            );
            slot.id = Some(world.add(ent));
        }
        for (i, rig) in self.cameras.iter_mut().enumerate() {
            rig.detector_rng = key.step_stream(Process::Detector(i));
        }
        self.world = world;
        self.steps = 0;
        self.done = false;
        let ado_visible = self.observe();
        self.prev_obs.clone_from(&self.obs);
        self.last_info = StepInfo {
            collision: false,
            destination: false,
            off_map: false,
            t: 0.0,
            setting: self.setting,
            ego: self.ego_state(),
            ado_visible,
            applied: Control::default(),
        };
    }

    fn ego_state(&self) -> EgoState {
        let e = self.world.get(self.ego);
        EgoState {
            x: e.center().x,
            y: e.center().y,
            heading: e.heading(),
            speed: e.speed(),
        }
    }

    /// Advances one low-level step under `action` (clipped to the scenario's bounds).
    pub fn step(&mut self, action: Control) -> Result<StepOutcome, EnvError> {
        if action.steering.is_nan() || action.acceleration.is_nan() {
            return Err(EnvError::NanAction {
                steering: action.steering,
                acceleration: action.acceleration,
            });
        }
        if self.done {
            return Err(EnvError::EpisodeOver);
        }
        let spec = &self.scenario.spec;
        let b = spec.action;
        let control = Control::new(
            action.steering.clamp(b.steering.lo, b.steering.hi),
            action
                .acceleration
                .clamp(b.acceleration.lo, b.acceleration.hi),
        );
        self.world.set_control(self.ego, control)?;
        let dt = self.world.dt;
        let step = u64::from(self.steps);
        for slot in &mut self.vehicles {
            if let Some(id) = slot.id {
                let c = slot.controller.act(
                    self.world.get(id),
                    self.world.get(self.ego),
                    dt,
                    slot.policy_rng.at(step),
                );
                self.world.set_control(id, c)?;
            }
        }
        self.world.tick();
        self.steps += 1;

        let collision = self.world.collision_exists(Some(self.ego));
        let ego = self.world.get(self.ego).center();
        let d = spec.ego.destination;
        let destination = !collision
            && (d.min[0].get()..=d.max[0].get()).contains(&ego.x)
            && (d.min[1].get()..=d.max[1].get()).contains(&ego.y);
        let off_map = !collision && !destination && !self.world.contains(self.ego);
        let terminated = collision || destination || off_map;
        let truncated = !terminated && self.steps >= self.max_steps;
        let r = &spec.reward;
        let reward = r.per_step.get()
            + if collision { r.collision.get() } else { 0.0 }
            + if destination {
                r.destination.get()
            } else {
                0.0
            };
        self.done = terminated || truncated;
        // Double buffering: keep the observation the action came from, write the new one.
        std::mem::swap(&mut self.obs, &mut self.prev_obs);
        let ado_visible = self.observe();
        // Built in a local and returned from it: reading it back from `self` after storing it
        // field by field stalled store-to-load forwarding (15 % of this function's samples).
        let info = StepInfo {
            collision,
            destination,
            off_map,
            t: self.world.t,
            setting: self.setting,
            ego: self.ego_state(),
            ado_visible,
            applied: control,
        };
        self.last_info = info;
        Ok(StepOutcome {
            reward,
            terminated,
            truncated,
            info,
        })
    }

    /// Builds the observation; returns whether the watched car is visible.
    fn observe(&mut self) -> bool {
        let scenario = &self.scenario;
        let spec = &scenario.spec;
        let ego = self.world.get(self.ego);
        self.obs.t = self.steps as f64 * spec.dt.get();
        self.obs.ego = VehicleObs {
            position: ego.center(),
            velocity: ego.velocity(),
            speed: ego.speed(),
            heading: ego.heading(),
        };
        self.obs.ego_progress = scenario.route.progress(ego.center());
        let ns = &spec.observation.noise;
        let step = u64::from(self.steps);
        for (i, slot) in self.vehicles.iter_mut().enumerate() {
            self.obs.vehicles[i] = slot.id.and_then(|id| {
                let visible = !spec.observation.occlusion
                    || self
                        .world
                        .is_visible_hinted(self.ego, id, None, &mut slot.sight_hint);
                if !visible {
                    return None;
                }
                let e = self.world.get(id);
                let rng = slot.noise_rng.at(step);
                let position = e.center() + Point::new(noise(rng, ns), noise(rng, ns));
                let velocity = e.velocity() + Point::new(noise(rng, ns), noise(rng, ns));
                Some(VehicleObs {
                    position,
                    velocity,
                    speed: velocity.norm(),
                    heading: e.heading(),
                })
            });
        }
        self.obs.fill_values(&scenario.layout);
        for ((rig, setup), image) in self
            .cameras
            .iter_mut()
            .zip(&scenario.cameras)
            .zip(&mut self.obs.images)
        {
            let layers = Layers {
                rgb: setup.kind == ImageKind::Rgb,
                depth: setup.kind == ImageKind::Depth,
            };
            let ground = scenario.ground.as_deref();
            rig.renderer
                .render(&self.world, self.ego, ground, layers, &mut rig.frame);
            match (setup.kind, &setup.detector) {
                (ImageKind::Rgb, _) => image.data.copy_from_slice(&rig.frame.rgb),
                (ImageKind::Depth, _) => {
                    for (dst, d) in image.data.chunks_exact_mut(4).zip(&rig.frame.depth) {
                        dst.copy_from_slice(&d.to_le_bytes());
                    }
                }
                (ImageKind::Detection, detector) => {
                    let seed = rig.detector_rng.at(step).next_u64();
                    let detector = detector.unwrap_or_default();
                    detector.detect(&rig.frame, &self.world, seed, &mut rig.boxes);
                    draw(&rig.boxes, image.width, image.height, &mut image.data);
                }
            }
        }
        self.obs.vehicles[scenario.watch_index()].is_some()
    }

    /// The latest frame of camera `index` (instance ids, and the buffers its kind needs).
    pub fn camera_frame(&self, index: usize) -> Option<&Frame> {
        self.cameras.get(index).map(|r| &r.frame)
    }
}

/// The scenario's world before anything moves: its buildings and paintings.
pub(crate) fn static_world(spec: &crate::spec::ScenarioSpec) -> World {
    let mut world = World::new(
        spec.dt.get(),
        spec.world.width.get(),
        spec.world.height.get(),
    );
    for s in &spec.statics {
        world.add(static_entity(s));
    }
    world
}

/// The ego car at `start` (its spec's start, shifted by its start noise).
pub(crate) fn ego_entity(e: &crate::spec::EgoSpec, start: Point) -> Entity {
    Entity::car(start, e.heading.get())
        .with_color(Color::EGO)
        .with_speed_limits(e.min_speed.get(), e.max_speed.get())
        .with_speed(e.speed.get())
}

/// Vehicle `v` at `start` (its spec's start, shifted by its start noise).
pub(crate) fn vehicle_entity(v: &crate::spec::VehicleSpec, start: Point) -> Entity {
    let h = v.heading.get();
    let mut ent = match v.kind {
        VehicleKind::Car => Entity::car(start, h),
        VehicleKind::Truck => {
            let size = v.size.map_or(Point::new(10.0, 3.0), |s| {
                Point::new(s[0].get(), s[1].get())
            });
            Entity::truck(start, h, size)
        }
    };
    if let (VehicleKind::Car, Some(s)) = (v.kind, v.size) {
        ent.body = nearmiss_sim::Body::Rectangle {
            size: Point::new(s[0].get(), s[1].get()),
        };
    }
    if let Some(c) = v.color {
        ent.color = c.0;
    }
    ent.with_speed_limits(v.min_speed.get(), v.max_speed.get())
        .with_speed(v.speed.get())
}

/// A building with the file's height, if it gives one.
fn with_height(e: Entity, height: &Option<crate::spec::Positive>) -> Entity {
    match height {
        Some(h) => e.with_height(h.get()),
        None => e,
    }
}

pub(crate) fn static_entity(s: &StaticSpec) -> Entity {
    let pt = |c: &[crate::spec::Finite; 2]| Point::new(c[0].get(), c[1].get());
    let sz = |c: &[crate::spec::Positive; 2]| Point::new(c[0].get(), c[1].get());
    let (mut e, color) = match s {
        StaticSpec::Building {
            center,
            size,
            heading,
            height,
            color,
        } => {
            let mut e = Entity::rectangle_building(pt(center), sz(size));
            e.pose.set_heading(heading.get());
            (with_height(e, height), color)
        }
        StaticSpec::CircleBuilding {
            center,
            radius,
            height,
            color,
        } => (
            with_height(Entity::circle_building(pt(center), radius.get()), height),
            color,
        ),
        StaticSpec::RingBuilding {
            center,
            inner_radius,
            outer_radius,
            height,
            color,
        } => (
            with_height(
                Entity::ring_building(pt(center), inner_radius.get(), outer_radius.get()),
                height,
            ),
            color,
        ),
        StaticSpec::Painting {
            center,
            size,
            heading,
            color,
        } => (
            Entity::painting(pt(center), sz(size), heading.get(), Color::WHITE),
            color,
        ),
    };
    if let Some(c) = color {
        e.color = c.0;
    }
    e
}
