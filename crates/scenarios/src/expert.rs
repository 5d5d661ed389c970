//! Rule-based experts: one rule family per kind of near-accident, one parameter set per mode.
//!
//! A mode is a row of numbers in the scenario file (`[[modes]]`), so a third mode is a file
//! change. All experts steer by pure pursuit along the ego's route and act only on what the
//! ego observes (noisy, occluded), after a reaction time for a newly seen car. They differ in
//! how hard they accelerate and brake, the time margin they demand and how they approach what
//! they cannot see.

use crate::observation::{Observation, VehicleObs};
use crate::policy::Policy;
use crate::rng::{uniform, Rng};
use crate::route::{pure_pursuit, Route};
use crate::spec::{ActionSpec, ExpertKind, ExpertSpec, Interval, ModeSpec};
use nearmiss_sim::geometry::Point;
use nearmiss_sim::Control;
use std::sync::Arc;

/// Car friction, m/s²: commanding it holds the speed.
const HOLD: f64 = 0.06;
/// Car length, metres (bumper-to-bumper gaps subtract it from centre distances).
const CAR_LENGTH: f64 = 4.0;

/// What an expert needs to know of its scenario.
#[derive(Clone, Debug)]
pub struct ExpertContext {
    /// Shared expert parameters from the file.
    pub spec: ExpertSpec,
    /// The ego's route.
    pub route: Arc<Route>,
    /// The target lane, for lane changes.
    pub alternative_route: Option<Arc<Route>>,
    /// Index of the watched vehicle in the observation.
    pub watch: usize,
    /// Index of the front vehicle, if any.
    pub front: Option<usize>,
    /// Action bounds.
    pub bounds: ActionSpec,
    /// Time step, seconds.
    pub dt: f64,
    /// Ego wheelbase l_f + l_r, metres.
    pub wheelbase: f64,
}

/// A rule-based expert driving in one mode.
#[derive(Clone, Debug)]
pub struct Expert {
    ctx: Arc<ExpertContext>,
    mode: ModeSpec,
    // Episode state.
    reaction: f64,
    seen_for: f64,
    safe_distance: f64,
    merging: bool,
}

impl Expert {
    /// The expert for `mode` in the scenario described by `ctx`.
    pub fn new(ctx: Arc<ExpertContext>, mode: ModeSpec) -> Self {
        Self {
            ctx,
            mode,
            reaction: 0.0,
            seen_for: 0.0,
            safe_distance: f64::INFINITY,
            merging: false,
        }
    }

    /// The mode's name.
    pub fn mode_name(&self) -> &str {
        &self.mode.name
    }

    fn go(&self, rng: &mut Rng) -> f64 {
        uniform(rng, self.mode.accel)
    }

    fn brake(&self, rng: &mut Rng) -> f64 {
        uniform(rng, self.mode.brake)
    }

    /// Time to cover `d` metres from speed `v` accelerating at the mode's mean acceleration.
    fn time_to_cover(&self, d: f64, v: f64) -> f64 {
        let a = (mid(self.mode.accel) - HOLD).max(1e-3);
        (-v + (v * v + 2.0 * a * d.max(0.0)).sqrt()) / a
    }

    fn crossing(&self, obs: &Observation, watched: Option<VehicleObs>, rng: &mut Rng) -> f64 {
        let ctx = &self.ctx;
        let s = obs.ego_progress;
        let v = obs.ego.speed;
        if ctx.spec.clear_s.is_some_and(|c| s > c.get()) {
            return uniform(rng, self.mode.clear_accel.unwrap_or(self.mode.accel));
        }
        if let Some(a) = watched {
            let dir = if a.speed > 0.1 {
                a.velocity * (1.0 / a.speed)
            } else {
                Point::from_angle(a.heading)
            };
            // A car in our lane ahead of us is an obstacle: stop short of it.
            if let Some(half) = ctx.spec.lane_half_width {
                let (s_ado, lateral) = ctx.route.project(a.position);
                if lateral.abs() < half.get() && s_ado > s {
                    let stopping = v * v / (2.0 * (-mid(self.mode.brake)).max(0.5));
                    let gap = s_ado - s - CAR_LENGTH;
                    return if gap > stopping + v * self.mode.margin.get() + 2.0 {
                        self.go(rng)
                    } else {
                        self.brake(rng)
                    };
                }
            }
            let conflict = match ctx.spec.conflict_s {
                Some(cs) => {
                    let p = ctx.route.point_at(cs.get());
                    let along = (p - a.position).dot(dir);
                    // A car already past the conflict point (by more than a car length) is no
                    // longer a threat.
                    (along > -CAR_LENGTH).then(|| (cs.get() - s, along.max(0.0) / a.speed.max(0.1)))
                }
                None if self.mode.pessimistic => {
                    // Worst case: it turns into our lane right where it is; it gets there when
                    // its sideways motion has covered the distance to our lane's edge.
                    let (s_ado, lateral) = ctx.route.project(a.position);
                    let tangent = ctx.route.point_at(s_ado + 1.0) - ctx.route.point_at(s_ado);
                    let normal = tangent.perp() * (1.0 / tangent.norm().max(1e-9));
                    // Sideways speed from the (noise-free) heading, so that a car holding its
                    // lane does not look as if it were swerving.
                    let towards =
                        -(Point::from_angle(a.heading).dot(normal)) * a.speed * lateral.signum();
                    let half = ctx.spec.lane_half_width.map_or(0.0, |h| h.get());
                    (towards > 0.1 && s_ado > s - CAR_LENGTH).then(|| {
                        (
                            s_ado - s + CAR_LENGTH,
                            (lateral.abs() - half).max(0.0) / towards,
                        )
                    })
                }
                None => ctx
                    .route
                    .ray_crossing(a.position, dir, s)
                    .map(|(sc, dist)| (sc - s, dist / a.speed.max(0.1))),
            };
            return match conflict {
                Some((d_ego, t_ado)) if d_ego > 0.0 => {
                    let t_ego = self.time_to_cover(d_ego, v);
                    if t_ego + self.mode.margin.get() < t_ado {
                        self.go(rng)
                    } else {
                        self.brake(rng)
                    }
                }
                _ => self.go(rng),
            };
        }
        // Nothing seen: a cautious mode creeps up to the corner that hides the cross street.
        if let (Some(window), Some(occ)) = (self.mode.creep_window, ctx.spec.occluder_s) {
            let t_occ = (occ.get() - s) / v.max(0.1);
            if s < occ.get() && window.contains(t_occ) {
                return match self.mode.creep_speed {
                    Some(cap) if v > cap.get() => self.brake(rng),
                    _ => 0.0,
                };
            }
        }
        self.go(rng)
    }

    fn following(&self, obs: &Observation, lead: Option<VehicleObs>, rng: &mut Rng) -> f64 {
        let v = obs.ego.speed;
        let Some(lead) = lead else {
            return self.go(rng);
        };
        let axis = Point::from_angle(obs.ego.heading);
        let gap = (lead.position - obs.ego.position).dot(axis) - CAR_LENGTH;
        if gap < -CAR_LENGTH {
            return self.go(rng); // the lead is behind us
        }
        let by_headway = self.mode.headway.map_or(f64::INFINITY, |h| h.get() * v);
        let threshold = self.safe_distance.min(by_headway).max(1.0);
        if gap > threshold {
            self.go(rng)
        } else if v < self.mode.stop_speed.get() {
            0.0
        } else {
            self.brake(rng)
        }
    }

    fn merge(&mut self, obs: &Observation, watched: Option<VehicleObs>, rng: &mut Rng) -> f64 {
        let v = obs.ego.speed;
        let axis = Point::from_angle(obs.ego.heading);
        let front = self.ctx.front.and_then(|i| obs.vehicles[i]);
        // The target lane's cars: nearest ahead and nearest behind, by longitudinal offset.
        let mut ahead: Option<(f64, VehicleObs)> = None;
        let mut behind: Option<(f64, VehicleObs)> = None;
        for c in [watched, front].into_iter().flatten() {
            let d = (c.position - obs.ego.position).dot(axis);
            if d > 0.0 {
                if ahead.is_none_or(|(a, _)| d < a) {
                    ahead = Some((d, c));
                }
            } else if behind.is_none_or(|(b, _)| -d < b) {
                behind = Some((-d, c));
            }
        }
        let front_gap = ahead.map_or(f64::INFINITY, |(d, _)| d - CAR_LENGTH);
        let rear_gap = behind.map_or(f64::INFINITY, |(d, _)| d - CAR_LENGTH);
        let headway = self.mode.headway.map_or(1.0, |h| h.get());
        if !self.merging {
            // The gap behind must also absorb the follower's closing speed over the headway.
            let closing = behind.map_or(0.0, |(_, c)| (c.speed - v).max(0.0));
            let need_front = self.mode.front_gap.map_or(0.0, |g| g.get());
            let need_rear = self.mode.rear_gap.map_or(0.0, |g| g.get()) + closing * headway;
            if front_gap >= need_front && rear_gap >= need_rear {
                self.merging = true;
            } else {
                // On the on-ramp, waiting for a gap: stop early enough to still steer over
                // before the ramp ends, and let a close follower pass.
                let remaining = self.ctx.route.length() - obs.ego_progress;
                let stopping = v * v / (2.0 * (-mid(self.mode.brake)).max(0.5));
                return if remaining < stopping + MERGE_LENGTH {
                    self.brake(rng)
                } else if rear_gap < need_rear && rear_gap < 2.0 * MERGE_LENGTH {
                    0.5 * self.brake(rng)
                } else {
                    self.go(rng)
                };
            }
        }
        // In (or moving into) the target lane: keep a time headway to whatever is ahead.
        if front_gap > headway * v {
            self.go(rng)
        } else {
            self.brake(rng)
        }
    }
}

/// Distance a lane change needs, metres.
const MERGE_LENGTH: f64 = 15.0;

fn mid(i: Interval) -> f64 {
    0.5 * (i.lo + i.hi)
}

impl Policy for Expert {
    fn reset(&mut self, rng: &mut Rng) {
        // No unit draw given: every parameter is drawn, as `uniform` draws it.
        self.reset_with(rng, &[]);
    }

    fn parameters(&self) -> Vec<crate::params::Parameter> {
        let mut out = Vec::new();
        let mut add = |name: &str, iv: Interval, unit: &'static str| {
            if iv.hi > iv.lo {
                out.push(crate::params::Parameter {
                    name: name.into(),
                    meaning: crate::params::Meaning::Uniform { interval: iv, unit },
                });
            }
        };
        add("ego.reaction", self.mode.reaction, "s");
        if let Some(d) = self.mode.safe_distance {
            add("ego.safe_distance", d, "m");
        }
        out
    }

    fn reset_with(&mut self, rng: &mut Rng, units: &[f64]) {
        // As `uniform`, with the unit draw given: lo + (hi − lo) · u; the draw it replaces is
        // still taken, so that what the policy draws later in the episode is unchanged.
        fn value(rng: &mut Rng, iv: Interval, given: &mut impl Iterator<Item = f64>) -> f64 {
            if iv.hi > iv.lo {
                let drawn = uniform(rng, Interval::new(0.0, 1.0));
                iv.lo + (iv.hi - iv.lo) * given.next().unwrap_or(drawn)
            } else {
                iv.lo
            }
        }
        let mut given = units.iter().copied();
        self.reaction = value(rng, self.mode.reaction, &mut given);
        self.safe_distance = self
            .mode
            .safe_distance
            .map_or(f64::INFINITY, |d| value(rng, d, &mut given));
        self.seen_for = 0.0;
        self.merging = false;
    }

    fn act(&mut self, obs: &Observation, rng: &mut Rng) -> Control {
        // (Borrowing rather than cloning the shared context: an atomic reference count
        // touched every step by every thread was the multi-threaded bottleneck.)
        let seen = obs.vehicles[self.ctx.watch];
        self.seen_for = if seen.is_some() {
            self.seen_for + self.ctx.dt
        } else {
            0.0
        };
        let watched = seen.filter(|_| self.seen_for >= self.reaction);
        let mut u = match self.ctx.spec.kind {
            ExpertKind::Crossing => self.crossing(obs, watched, rng),
            ExpertKind::Following => self.following(obs, watched, rng),
            ExpertKind::Merge => self.merge(obs, watched, rng),
        };
        if let Some(cap) = self.mode.cruise_speed {
            if obs.ego.speed >= cap.get() && u > HOLD {
                u = HOLD;
            }
        }
        // Steering: pure pursuit along the lane we are in (or changing into).
        let ctx = &*self.ctx;
        let route = match (&ctx.alternative_route, self.merging) {
            (Some(alt), true) => alt,
            _ => &ctx.route,
        };
        let s = if self.merging {
            route.progress(obs.ego.position)
        } else {
            obs.ego_progress
        };
        let target = route.point_at(s + ctx.spec.lookahead.get());
        let axis = Point::from_angle(obs.ego.heading);
        let steer = pure_pursuit(obs.ego.position, axis, target, ctx.wheelbase);
        let b = &ctx.bounds;
        Control::new(
            steer.clamp(b.steering.lo, b.steering.hi),
            u.clamp(b.acceleration.lo, b.acceleration.hi),
        )
    }
}

/// A policy that picks one of several mode policies every `decision_steps` steps.
#[derive(Debug)]
pub struct ModeSwitcher<P> {
    modes: Vec<P>,
    rule: SwitchRule,
    decision_steps: u32,
    step: u32,
    current: usize,
    /// The mode used at each step of the episode so far.
    pub history: Vec<usize>,
}

/// How a [`ModeSwitcher`] chooses.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SwitchRule {
    /// Uniformly at random at every decision (the paper's Random baseline).
    Random,
    /// A hand-written rule: mode `inside` while the ego's route progress is within `zone`
    /// (metres), the watched car is observed ahead within `near` metres and faster than
    /// `faster_than` m/s (an absent condition holds), `outside` otherwise.
    Zone {
        /// Progress interval, metres.
        zone: Option<Interval>,
        /// Distance to the observed watched car, metres.
        near: Option<f64>,
        /// Speed of the observed watched car, m/s.
        faster_than: Option<f64>,
        /// Index of the watched car in the observation.
        watch: usize,
        /// Mode index inside the zone.
        inside: usize,
        /// Mode index outside.
        outside: usize,
    },
}

impl<P: Policy> ModeSwitcher<P> {
    /// A switcher over `modes`, deciding every `decision_steps` low-level steps.
    pub fn new(modes: Vec<P>, rule: SwitchRule, decision_steps: u32) -> Self {
        Self {
            modes,
            rule,
            decision_steps: decision_steps.max(1),
            step: 0,
            current: 0,
            history: Vec::new(),
        }
    }
}

impl<P: Policy> Policy for ModeSwitcher<P> {
    fn reset(&mut self, rng: &mut Rng) {
        for m in &mut self.modes {
            m.reset(rng);
        }
        self.step = 0;
        self.history.clear();
    }

    fn act(&mut self, obs: &Observation, rng: &mut Rng) -> Control {
        if self.step.is_multiple_of(self.decision_steps) {
            self.current = match self.rule {
                SwitchRule::Random => (uniform(rng, Interval::new(0.0, self.modes.len() as f64))
                    as usize)
                    .min(self.modes.len() - 1),
                SwitchRule::Zone {
                    zone,
                    near,
                    faster_than,
                    watch,
                    inside,
                    outside,
                } => {
                    let in_zone = zone.is_none_or(|z| z.contains(obs.ego_progress));
                    let close = near.is_none_or(|r| {
                        obs.vehicles[watch].is_some_and(|a| {
                            let rel = a.position - obs.ego.position;
                            rel.norm() < r && rel.dot(Point::from_angle(obs.ego.heading)) > 0.0
                        })
                    });
                    let fast = faster_than
                        .is_none_or(|f| obs.vehicles[watch].is_some_and(|a| a.speed > f));
                    if in_zone && close && fast {
                        inside
                    } else {
                        outside
                    }
                }
            };
        }
        self.step += 1;
        self.history.push(self.current);
        // Every mode sees every observation, so that their memories (reaction timers) stay
        // current; only the chosen one's action is used.
        let mut chosen = Control::default();
        for (i, m) in self.modes.iter_mut().enumerate() {
            if i == self.current {
                chosen = m.act(obs, rng);
            } else {
                m.observe(obs, rng);
            }
        }
        chosen
    }
}
